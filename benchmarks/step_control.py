"""The error-controlled communication step against fixed steps, on the paper's `mobile` and
`mobile_as_printed` cases through the FMI master, in one run.

For each case two references, from benchmarks/accuracy_study.py's ladders (direct engine: the
FMI master's arithmetic, bit for bit):
  - v*, the converged solution (space and time refined, Richardson): the accuracy target is
    ‖w‖ within 1e-4 relative and θ within 5e-5 of it at t = 5, 10, 15, 20;
  - v_h, the solution at the case's own n_cells with the time step refined to zero (the time
    ladder's Richardson): what a run at those cells would give with exact time stepping.
The total error (against v*) is a spatial part, the same in every run at these cells, plus the
time error (against v_h), the only part the communication step changes; the two partly cancel,
so the total error of a fixed step is not monotonic in h. Runs are therefore compared on the
time error: for each of a ladder of fixed steps h (dt_max as in the scenario) and each
tolerance of a sweep tol = 1e-3 … 1e-7 it prints the communication steps (rejected included),
the wall time, the worst ‖w‖ (relative) and θ (absolute) errors of both kinds, and for each
tolerance the fixed step of the same accuracy with the ratios of steps and wall time.

The headline, at the default tolerance: the total errors must be within the accuracy target;
the fixed step of the same accuracy is the largest h of the ladder whose time errors are both
no larger; printed: its steps over the adaptive run's (target ≥ 3) and the adaptive wall time
over its (target ≤ 0.6). A work–precision plot (steps and wall time against the time error)
is written to docs/figures/work_precision.png (--plot changes it).
Usage: .venv/bin/python benchmarks/step_control.py [--cases mobile,mobile_as_printed]
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np
from accuracy_study import (
    TOL_THETA,
    TOL_W,
    Ladders,
    errors,
    richardson,
    sample,
    values_at_times,
    with_resolution,
)

from orchestrator.config.scenario import STEP_CONTROL_SETTINGS, load_scenario
from orchestrator.files import write_figure
from orchestrator.run.runner import fmus_for, run_case

ROOT = Path(__file__).resolve().parents[1]
#: fixed steps that divide 5 s (the report times' spacing) into whole steps
FIXED = (0.04, 0.025, 0.02, 0.0125, 0.01, 0.008, 0.00625, 0.005, 0.004, 0.003125, 0.0025, 0.002)
TOLS = (1e-3, 1e-4, 1e-5, 1e-6, 1e-7)
DEFAULT_TOL = next(s.default for s in STEP_CONTROL_SETTINGS if s.name == "tol")


def run_point(case, fmus) -> dict:
    """Errors need v*: this returns the values, steps and wall time of one run."""
    t0 = time.perf_counter()
    run = run_case(case, "fmi", fmus)
    wall = time.perf_counter() - t0
    if not run.ok:
        raise SystemExit(f"{case.name}: {run.error}")
    values = values_at_times(run)
    steps, rejected = run.steps.accepted + run.steps.rejected, run.steps.rejected
    return {"values": values, "steps": steps, "rejected": rejected, "wall": wall}


def with_step(case, h: float):
    return dataclasses.replace(case, master=dataclasses.replace(case.master, step=h))


def with_tol(case, tol: float):
    master = dataclasses.replace(case.master, step_control={"tol": tol})
    return dataclasses.replace(case, master=master)


def references(case) -> tuple[np.ndarray, np.ndarray, list[bool]]:
    """(v*, v_h, which rows move): the converged solution and the time-converged one at the
    case's n_cells (module docstring)."""
    n, h_s = int(case.plant["n_cells"]), float(case.plant["dt_max"])

    def at(cells: int, h: float) -> np.ndarray:
        return sample(with_resolution(case, cells, h, h), "direct", None)[0]

    space = [at(c, h_s) for c in (400, 800, 1600, 3200)]
    time_ = [at(n, h) for h in (h_s, h_s / 2, h_s / 4)]
    converged, _, moving = Ladders(space, time_, time_[0]).converged()
    v_h, _, _ = richardson(time_, 2.0)
    return converged, v_h, moving


def study(case, fmus, repeats: int) -> dict:
    converged, v_h, moving = references(case)

    def measured(c) -> dict:
        best = None
        for _ in range(repeats):  # the fastest of `repeats`, same values every time
            point = run_point(c, fmus)
            if best is None or point["wall"] < best["wall"]:
                best = point
        assert best is not None
        best["w"], best["theta"] = errors(best["values"], converged, moving)
        best["w_time"], best["theta_time"] = errors(best["values"], v_h, moving)
        return best

    fixed = {h: measured(with_step(case, h)) for h in FIXED}
    adaptive = {tol: measured(with_tol(case, tol)) for tol in sorted({*TOLS, DEFAULT_TOL})}
    return {"fixed": fixed, "adaptive": adaptive}


def same_accuracy(fixed: dict[float, dict], p: dict) -> float | None:
    """The largest fixed step whose time errors (‖w‖ and θ) are both no larger than p's."""
    same = [
        h
        for h, f in fixed.items()
        if f["w_time"] <= p["w_time"] and f["theta_time"] <= p["theta_time"]
    ]
    return max(same) if same else None


def report(name: str, result: dict, default_h: float) -> None:
    fixed, adaptive = result["fixed"], result["adaptive"]
    print(f"\n## {name}")
    print(
        f"{'':>22} {'':>7} {'':>9} {'':>7}   {'total error (v*)':^21}   {'time error (v_h)':^21}"
        "   same time accuracy"
    )
    print(
        f"{'run':>22} {'steps':>7} {'rejected':>9} {'wall s':>7}   {'‖w‖ rel':>10} {'θ abs':>10}"
        f"   {'‖w‖ rel':>10} {'θ abs':>10}   {'fixed h':>8} {'steps ×':>7} {'wall ×':>6}"
    )

    def row(label: str, p: dict, rejected: str, tail: str = "") -> None:
        print(
            f"{label:>22} {p['steps']:>7} {rejected:>9} {p['wall']:>7.3f}   {p['w']:>10.2e} "
            f"{p['theta']:>10.2e}   {p['w_time']:>10.2e} {p['theta_time']:>10.2e}{tail}"
        )

    for h, p in fixed.items():
        row(f"fixed h = {h:g}", p, "")
    for tol, p in adaptive.items():
        h = same_accuracy(fixed, p)
        tail = (
            "   (finer than the ladder)"
            if h is None
            else f"   {h:>8g} {fixed[h]['steps'] / p['steps']:>7.2f} "
            f"{p['wall'] / fixed[h]['wall']:>6.2f}"
        )
        row(f"tol = {tol:g}", p, str(p["rejected"]), tail)
    a = adaptive[DEFAULT_TOL]
    ok = a["w"] <= TOL_W and a["theta"] <= TOL_THETA
    print(
        f"default tol = {DEFAULT_TOL:g}: total errors ‖w‖ {a['w']:.2e} (≤ {TOL_W:g}), θ "
        f"{a['theta']:.2e} (≤ {TOL_THETA:g}): {'within' if ok else 'NOT within'} the accuracy "
        "target"
    )
    h = same_accuracy(fixed, a)
    if h is None:
        print("no fixed step of the ladder reaches that accuracy: refine FIXED")
        return
    p = fixed[h]
    print(
        f"the fixed step with the same time accuracy: h = {h:g} ({p['steps']} steps, "
        f"{p['wall']:.3f} s; time errors ‖w‖ {p['w_time']:.2e}, θ {p['theta_time']:.2e})"
    )
    print(
        f"steps fixed / adaptive = {p['steps'] / a['steps']:.2f} (target ≥ 3); "
        f"wall adaptive / fixed = {a['wall'] / p['wall']:.2f} (target ≤ 0.6)"
    )
    d = fixed.get(default_h)
    if d is not None:
        print(
            f"(the scenario's own fixed step h = {default_h:g}: {d['steps']} steps, "
            f"{d['wall']:.3f} s; adaptive / it: steps {a['steps'] / d['steps']:.2f}, "
            f"wall {a['wall'] / d['wall']:.2f})"
        )


def plot(results: dict[str, dict], path: Path) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9.0, 3.8), layout="constrained")
    FigureCanvasAgg(fig)
    ax_steps, ax_wall = fig.subplots(1, 2)
    for (name, result), colour in zip(results.items(), ("tab:blue", "tab:red"), strict=False):
        for kind, marker, style in (("fixed", "s", "--"), ("adaptive", "o", "-")):
            points = list(result[kind].values())
            order = np.argsort([p["w_time"] for p in points])
            err = np.array([points[i]["w_time"] for i in order])
            for ax, key in ((ax_steps, "steps"), (ax_wall, "wall")):
                ax.loglog(
                    err,
                    [points[i][key] for i in order],
                    style,
                    marker=marker,
                    color=colour,
                    label=f"{name}: {'fixed h' if kind == 'fixed' else 'step control (tol)'}",
                )
    for ax, label in ((ax_steps, "communication steps (rejected included)"), (ax_wall, "wall s")):
        ax.set_xlabel("worst ‖w‖ time error at t = 5, 10, 15, 20 (relative to v_h)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, which="both")
    ax_steps.legend(fontsize=7)
    fig.suptitle("Work against precision: fixed steps and the error-controlled step (FMI master)")
    return write_figure(fig, path, dpi=110)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", default="mobile,mobile_as_printed")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--fmus", type=Path, default=ROOT / "build" / "fmus")
    parser.add_argument(
        "--plot", type=Path, default=ROOT / "docs" / "figures" / "work_precision.png"
    )
    args = parser.parse_args()
    scenario = load_scenario(ROOT / "scenarios" / "paper.toml")
    results = {}
    for name in args.cases.split(","):
        case = scenario.case(name)
        fmus = fmus_for(case, args.fmus)
        results[name] = study(case, fmus, args.repeats)
        report(name, results[name], case.master.step)
    print(f"\nwork–precision plot: {plot(results, args.plot)}")


if __name__ == "__main__":
    main()
