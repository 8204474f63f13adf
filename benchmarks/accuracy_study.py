"""Accuracy of the default resolution: ‖w(t)‖ and θ(t) of the paper's cases against converged values.

For each case of scenarios/paper.toml, through the FMI master (`run_case(case, "fmi", fmus)`):

  - the defaults: the case as the scenario file gives it (n_cells, dt_max, the master's step);
  - a space ladder: n_cells = N0, 2·N0, 4·N0, 8·N0 at the step h_s (dt_max = h_s);
  - a time ladder: the communication step h and dt_max halved together, h = 4·h_s … h_s/2, at
    n_cells = N_t (a rung of the space ladder).

The error is taken as separable, v(N, h) ≈ v* + a·N⁻² + b·h^q. Richardson extrapolation of each
ladder's finest three rungs (with the observed order where it is sane, else the formal one: 2
in space, 2 in time) gives v(∞, h_s) and v(N_t, 0), and v* = v(∞, h_s) + v(N_t, 0) − v(N_t, h_s).
It prints the observed orders, and per case and time t = 5, 10, 15, 20 the converged values, the
error of the defaults (‖w‖ relative, θ absolute) with PASS/FAIL against 1e-4 / 5e-5, and the
margin tol/|error|. The uncertainty column is the spread between the extrapolations with the
observed and the formal orders (space and time added).

Usage: .venv/bin/python benchmarks/accuracy_study.py [--cases mobile,fixed] [--engine direct]
`--engine direct` runs the same numerics in-process with one coupling step per h, which is bit
for bit the FMI master's arithmetic (tests/orchestrator/test_master.py), only faster.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from orchestrator.config.scenario import load_scenario
from orchestrator.run.runner import fmus_for, run_case, value_at

ROOT = Path(__file__).resolve().parents[1]
TIMES = (5.0, 10.0, 15.0, 20.0)
TOL_W = 1e-4  # relative, ‖w(t)‖
TOL_THETA = 5e-5  # absolute, θ_i(t)


def with_resolution(case, n_cells: int, dt_max: float, step: float):
    """The case with the plant's n_cells and dt_max and the master's step replaced."""
    return dataclasses.replace(
        case,
        plant={**case.plant, "n_cells": n_cells, "dt_max": dt_max},
        master=dataclasses.replace(case.master, step=step),
    )


def sample(case, engine: str, fmus) -> tuple[np.ndarray, float]:
    """(values, wall seconds): rows ‖w‖, θ1, …, θn; columns the times TIMES."""
    t0 = time.perf_counter()
    run = (
        run_case(case, "fmi", fmus)
        if engine == "fmi"
        else run_case(case, "direct", direct_substeps=1)
    )
    if not run.ok:
        raise RuntimeError(f"{case.name}: {run.error}")
    return values_at_times(run), time.perf_counter() - t0


def values_at_times(run) -> np.ndarray:
    """Rows ‖w‖, θ1, …, θn; columns the times TIMES, of a finished run."""
    cols = ["w_norm"] + [f"theta[{i + 1}]" for i in range(run.case.master.n_agents)]
    return np.array([[value_at(run.result, c, t) for t in TIMES] for c in cols])


def richardson(v: list[np.ndarray], formal: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """From three rungs refined by 2 each: (extrapolated, observed order, spread).

    The observed order p = log2((v0 − v1)/(v1 − v2)) is used where it lies in [1, 4] and the
    differences are above rounding, else the formal order; the spread is the difference between
    the extrapolations with the two orders (an uncertainty of the converged value).
    """
    d1, d2 = v[0] - v[1], v[1] - v[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        p = np.log2(np.abs(d1 / d2))
    scale = np.maximum(np.abs(v[2]), 1e-300)
    sane = np.isfinite(p) & (p >= 1.0) & (p <= 4.0) & (np.abs(d2) > 1e-13 * scale)
    order = np.where(sane, p, formal)
    extrap = v[2] - (v[1] - v[2]) / (2.0**order - 1.0)
    formal_extrap = v[2] - (v[1] - v[2]) / (2.0**formal - 1.0)
    return extrap, np.where(sane, p, np.nan), np.abs(extrap - formal_extrap)


@dataclass
class Ladders:
    """The values (rows ‖w‖, θ1, …; columns TIMES) of a space ladder (cells refined by 2 at
    the step h_s), a time ladder (h and dt_max halved together at n_cells = N_t) and the run
    they share (N_t, h_s)."""

    space: list[np.ndarray]
    time: list[np.ndarray]
    shared: np.ndarray

    def converged(self) -> tuple[np.ndarray, np.ndarray, list[bool]]:
        """(v*, its uncertainty, which rows move): v* = v(∞, h_s) + v(N_t, 0) − v(N_t, h_s)."""
        v_space, _, u_space = richardson(self.space[-3:], 2.0)
        v_time, _, u_time = richardson(self.time[-3:], 2.0)
        n_rows = self.shared.shape[0]
        moving = [True] + [
            bool(np.ptp(np.array([s[r] for s in self.space])) > 0) for r in range(1, n_rows)
        ]
        return v_space + v_time - self.shared, u_space + u_time, moving


def converged_values(
    case, engine: str, fmus, cells: list[int], steps: list[float], n_t: int, h_s: float
) -> tuple[np.ndarray, np.ndarray, list[bool]]:
    """v* of `case` from its ladders (`Ladders.converged`), the runs made here."""
    space = [sample(with_resolution(case, n, h_s, h_s), engine, fmus)[0] for n in cells]
    time_ = [sample(with_resolution(case, n_t, h, h), engine, fmus)[0] for h in steps]
    shared = space[cells.index(n_t)] if n_t in cells else time_[steps.index(h_s)]
    return Ladders(space, time_, shared).converged()


def study_case(
    case,
    engine: str,
    fmus,
    cells: list[int],
    steps: list[float],
    n_t: int,
    h_s: float,
    candidates: list[tuple[int, float, float]],
):
    """Print the ladders' orders and the defaults' errors for one case; returns the worst
    (‖w‖ relative error, θ absolute error) of the defaults, then of each candidate
    resolution (n_cells, dt_max, step)."""
    m = case.master
    n_def, dt_def, h_def = int(case.plant["n_cells"]), float(case.plant["dt_max"]), m.step
    print(f"\n## {case.name}: defaults n_cells = {n_def}, dt_max = {dt_def:g}, step = {h_def:g}")
    runs: dict[tuple[int, float], np.ndarray] = {}
    seconds = 0.0

    def at(n_cells: int, h: float, dt_max: float | None = None) -> np.ndarray:
        nonlocal seconds
        key = (n_cells, h) if dt_max is None else (n_cells, h, dt_max)
        if key not in runs:
            values, wall = sample(
                with_resolution(case, n_cells, h if dt_max is None else dt_max, h), engine, fmus
            )
            runs[key] = values
            seconds += wall
        return runs[key]

    ladders = Ladders([at(n, h_s) for n in cells], [at(n_t, h) for h in steps], at(n_t, h_s))
    default = at(n_def, h_def, dt_def) if dt_def != h_def else at(n_def, h_def)
    converged, spread, moving = ladders.converged()
    _, p_space, _ = richardson(ladders.space[-3:], 2.0)
    _, p_time, _ = richardson(ladders.time[-3:], 2.0)
    _, p_space0, _ = richardson(ladders.space[:3], 2.0)
    _, p_time0, _ = richardson(ladders.time[:3], 2.0)
    names = ["‖w‖"] + [f"θ{i + 1}" for i in range(m.n_agents)]
    print(
        f"runs: cells {cells} at h = {h_s:g}; h {steps} at n_cells = {n_t}; {engine} engine, "
        f"{seconds:.0f} s"
    )
    for r, name in enumerate(names):
        if not moving[r] and r > 0:
            continue
        fmt = lambda a: " ".join("   -" if not np.isfinite(x) else f"{x:4.2f}" for x in a)  # noqa: E731
        print(
            f"observed orders of {name:4} at t = 5/10/15/20: space {fmt(p_space0[r])} | "
            f"{fmt(p_space[r])}; time {fmt(p_time0[r])} | {fmt(p_time[r])}"
        )
    print(
        f"{'t':>4} {'‖w‖ converged':>14} {'±':>8} {'‖w‖ default':>12} {'rel error':>10} "
        f"{'':4} {'margin':>6} | {'θ abs errors':>22} {'±':>8} {'':4} {'margin':>6}"
    )
    for c, t in enumerate(TIMES):
        w_err = (default[0, c] - converged[0, c]) / converged[0, c]
        w_unc = spread[0, c] / converged[0, c]
        th_err = [default[r, c] - converged[r, c] for r in range(1, len(names)) if moving[r]]
        th_unc = max([spread[r, c] for r in range(1, len(names)) if moving[r]], default=0.0)
        th_max = max((abs(e) for e in th_err), default=0.0)
        th_text = ", ".join(f"{e:+.2e}" for e in th_err) if th_err else "(fixed)"
        print(
            f"{t:4.0f} {converged[0, c]:14.9f} {w_unc:8.1e} {default[0, c]:12.9f} {w_err:+10.2e} "
            f"{'PASS' if abs(w_err) <= TOL_W else 'FAIL'} {TOL_W / max(abs(w_err), 1e-300):6.1f} | "
            f"{th_text:>22} {th_unc:8.1e} "
            f"{'PASS' if th_max <= TOL_THETA else 'FAIL'} "
            f"{TOL_THETA / max(th_max, 1e-300) if th_err else math.inf:6.1f}"
        )
    worst = [errors(default, converged, moving)]
    for n_c, dt_c, h_c in candidates:
        worst.append(errors(at(n_c, h_c, None if dt_c == h_c else dt_c), converged, moving))
        print(
            f"candidate n_cells = {n_c}, dt_max = {dt_c:g}, step = {h_c:g}: worst ‖w‖ rel "
            f"{worst[-1][0]:.2e}, θ abs {worst[-1][1]:.2e}"
        )
    return worst


def errors(values: np.ndarray, converged: np.ndarray, moving: list[bool]) -> tuple[float, float]:
    """The worst ‖w‖ relative and θ absolute errors of `values` over the times."""
    w = float(np.max(np.abs(values[0] - converged[0]) / converged[0]))
    th = [
        float(np.max(np.abs(values[r] - converged[r]))) for r in range(1, len(moving)) if moving[r]
    ]
    return w, max(th, default=0.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "paper.toml")
    parser.add_argument("--cases", default="", help="comma-separated (default: all)")
    parser.add_argument("--engine", choices=("fmi", "direct"), default="fmi")
    parser.add_argument("--cells", default="400,800,1600,3200", help="space ladder, ratio 2")
    parser.add_argument("--steps", default="0.04,0.02,0.01,0.005", help="time ladder, ratio 2")
    parser.add_argument("--time-cells", type=int, default=1600, help="n_cells of the time ladder")
    parser.add_argument("--space-step", type=float, default=0.01, help="step of the space ladder")
    parser.add_argument(
        "--candidates",
        default="",
        help="other resolutions to judge, 'n_cells/dt_max/step,…' (e.g. 1000/0.01/0.01)",
    )
    parser.add_argument("--fmus", type=Path, default=ROOT / "build" / "fmus")
    args = parser.parse_args()
    candidates = [
        (int(n), float(dt), float(h))
        for n, dt, h in (c.split("/") for c in args.candidates.split(",") if c)
    ]
    scenario = load_scenario(args.scenario)
    names = [c for c in args.cases.split(",") if c] or list(scenario.cases)
    cells = [int(x) for x in args.cells.split(",")]
    steps = [float(x) for x in args.steps.split(",")]
    if args.time_cells not in cells or args.space_step not in steps:
        parser.error("--time-cells must be a rung of --cells and --space-step one of --steps")
    print(
        f"accuracy of the defaults of {args.scenario.name}: ‖w(t)‖ within {TOL_W:g} relative and "
        f"θ(t) within {TOL_THETA:g} of the converged values, t = {', '.join(f'{t:g}' for t in TIMES)}"
    )
    summary = []
    for name in names:
        case = scenario.case(name)
        fmus = fmus_for(case, args.fmus) if args.engine == "fmi" else None
        worst = study_case(
            case, args.engine, fmus, cells, steps, args.time_cells, args.space_step, candidates
        )
        summary.append((name, worst))
    labels = ["defaults"] + [f"{n}/{dt:g}/{h:g}" for n, dt, h in candidates]
    for j, label in enumerate(labels):
        print(f"\n## summary, {label}: the worst error over t = 5, 10, 15, 20")
        print(f"{'case':>20} {'‖w‖ rel':>9} {'':4} {'margin':>6} {'θ abs':>9} {'':4} {'margin':>6}")
        for name, worst in summary:
            w, th = worst[j]
            print(
                f"{name:>20} {w:9.2e} {'PASS' if w <= TOL_W else 'FAIL'} "
                f"{TOL_W / max(w, 1e-300):6.1f} {th:9.2e} {'PASS' if th <= TOL_THETA else 'FAIL'} "
                f"{TOL_THETA / th if th > 0 else math.inf:6.1f}"
            )


if __name__ == "__main__":
    main()
