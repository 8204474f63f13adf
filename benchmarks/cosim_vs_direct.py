"""The paper's `mobile` case through the FMI master: against its kernel limit, against the
direct engine, and with 64 agents against 2 — every ratio measured in this one run.

Printed (each time the best of --repeats runs, taken in turns with what it is compared with,
FMUs extracted once per process):
  1. cost / kernel: the FMI master's wall time for the whole case at the defaults over the
     kernel limit, two pre-factored tridiagonal solves per internal plant step
     (`scipy.sparse.linalg.splu(M − (1 − 1/√2)·dt·A).solve` twice, at the same n_cells and
     dt, times the run's internal steps). Target ≤ 8, aim 5.
  2. FMI / direct: the same case through fmpy and the FMUs against the direct engine (the
     same numerics in-process, same coupling step), at the default n_cells and at 2000.
     Target ≤ 1.3. With it the time inside FMI calls against the numerics.
  3. 64 / 2 agents: the cost per communication step of the case with 64 agents (FMUs built
     for n = 64, θ0 spread on [0.2, 0.8], Γ with 20 on the diagonal and 10 beside it) over
     the case with 2, both over T = 5 s through the FMI master. Target ≤ 3.
Usage: .venv/bin/python benchmarks/cosim_vs_direct.py [--stop-time 20] [--repeats 3]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import tempfile
from pathlib import Path

from plant_step_cost import time_kernel

from fmus.agents.config import paper_gamma
from fmus.common.paper import paper_positions
from orchestrator.config.scenario import load_scenario
from orchestrator.fmu.build import MODELS, BuildOptions, build_fmu
from orchestrator.run.runner import fmus_for, run_case

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper.toml"


def best_run(case, engine: str, fmus, repeats: int):
    """The fastest of `repeats` runs (the first one extracts the FMUs)."""
    kwargs = {"direct_substeps": 1} if engine == "direct" else {}
    best = None
    for _ in range(repeats):
        run = run_case(case, engine, fmus, **kwargs)
        if not run.ok:
            sys.exit(f"{case.name} ({engine}) failed: {run.error}")
        if best is None or run.wall_seconds < best.wall_seconds:
            best = run
    return best


def with_stop(case, stop_time: float):
    return dataclasses.replace(case, master=dataclasses.replace(case.master, stop_time=stop_time))


def many_agents_case(n: int, stop_time: float, folder: Path):
    """The `mobile` case with n agents (the paper's per-agent values for every agent)."""
    base = PAPER.read_text(encoding="utf-8")
    head, _, rest = base.partition("[agents]")
    _, _, cases = rest.partition("\n[cases.")
    agents = "\n".join(
        [
            "[agents]",
            'law = "theorem1"',
            "p = 1.0",
            "eps = 0.035",
            "l = 1.0",
            "R = inf",
            "m = 1.0",
            "k = 0.002",
            "d = 0.5",
            "r = 20.0",
            f"theta0 = {list(paper_positions(n))}",
            "theta_dot0 = 0.0",
            f"Gamma = {[list(row) for row in paper_gamma(n)]}",
        ]
    )
    text = head.replace("n_agents = 2", f"n_agents = {n}") + agents + "\n\n[cases." + cases
    path = folder / f"paper_{n}.toml"
    path.write_text(text, encoding="utf-8")
    return with_stop(load_scenario(path).case("mobile"), stop_time)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop-time", type=float, default=20.0)
    parser.add_argument("--agents-stop-time", type=float, default=5.0)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--fmus", type=Path, default=ROOT / "build" / "fmus")
    args = parser.parse_args()
    base = with_stop(load_scenario(PAPER).case("mobile"), args.stop_time)
    m = base.master
    fmus = fmus_for(base, args.fmus)
    n_cells, dt_max = base.plant["n_cells"], base.plant["dt_max"]
    print(
        f"paper case `mobile`, T = {m.stop_time:g} s, h = {m.step} s, {m.scheme}, "
        f"interpolate = {m.interpolate}, n_cells = {n_cells}, dt_max = {dt_max} s"
    )

    # 1. The whole run against its kernel limit, measured in turns (the machine's load
    # changes over a run: each side keeps its fastest turn).
    internal = math.ceil(m.step / dt_max - 1e-9)
    fmi = direct_default = None
    kernel_step = math.inf
    for _ in range(args.repeats):
        run = best_run(base, "fmi", fmus, 1)
        fmi = run if fmi is None or run.wall_seconds < fmi.wall_seconds else fmi
        kernel_step = min(kernel_step, time_kernel(n_cells, 200, 3, dt_max=dt_max, h=m.step))
        run = best_run(base, "direct", None, 1)  # for part 2, in the same turns
        if direct_default is None or run.wall_seconds < direct_default.wall_seconds:
            direct_default = run
    assert fmi is not None
    kernel = kernel_step * m.n_steps
    print(
        f"1. FMI master {fmi.wall_seconds:.3f} s; kernel limit {kernel:.3f} s "
        f"({m.n_steps} steps × {internal} internal × 2 solves of {kernel_step / 2e-6 / internal:.1f} µs)"
    )
    print(f"   cost / kernel = {fmi.wall_seconds / kernel:.2f} (target ≤ 8, aim 5)")

    # 2. FMI against direct, at the default resolution and at 2000 cells.
    print(
        f"2. {'n_cells':>8} {'FMI s':>7} {'direct s':>9} {'FMI/direct':>11} {'FMI calls s':>12} "
        f"{'numerics s':>11} {'master(FMI) s':>14}"
    )
    for cells in dict.fromkeys((n_cells, 2000)):
        case = dataclasses.replace(base, plant={**base.plant, "n_cells": cells})
        # In turns, as above: both engines see the same states of the machine.
        via = fmi if cells == n_cells else None
        direct = direct_default if cells == n_cells else None
        for _ in range(0 if cells == n_cells else args.repeats):
            run = best_run(case, "fmi", fmus, 1)
            via = run if via is None or run.wall_seconds < via.wall_seconds else via
            run = best_run(case, "direct", None, 1)
            direct = run if direct is None or run.wall_seconds < direct.wall_seconds else direct
        assert via is not None and direct is not None
        print(
            f"   {cells:>8} {via.wall_seconds:>7.3f} {direct.wall_seconds:>9.3f} "
            f"{via.wall_seconds / direct.wall_seconds:>11.2f} {via.slave_call_seconds:>12.3f} "
            f"{direct.slave_call_seconds:>11.3f} {via.wall_seconds - via.slave_call_seconds:>14.3f}"
        )
    print("   FMI / direct target: ≤ 1.3")

    # 3. 64 agents against 2, per communication step, through the FMI master.
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        per_step = {}
        for n in (2, 64):
            case = many_agents_case(n, args.agents_stop_time, folder)
            built = {
                model: build_fmu(model, BuildOptions(n, case.master.profile_points), folder)
                for model in MODELS
            }
            run = best_run(case, "fmi", built, args.repeats)
            per_step[n] = run.wall_seconds / case.master.n_steps
    print(
        f"3. per communication step (T = {args.agents_stop_time:g} s): 2 agents "
        f"{per_step[2] * 1e6:.0f} µs, 64 agents {per_step[64] * 1e6:.0f} µs; "
        f"64 / 2 = {per_step[64] / per_step[2]:.2f} (target ≤ 3)"
    )


if __name__ == "__main__":
    main()
