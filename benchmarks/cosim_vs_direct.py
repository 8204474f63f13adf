"""The paper's `mobile` case: the FMI master against the direct engine, in one run.

For n_cells = 200 and 2000 it times the co-simulation (both FMUs through fmpy and the gateway)
and the direct engine (the same numerics in-process, with the same coupling step, so both do
identical arithmetic), and prints:
  - the ratio FMI / direct wall time;
  - the time spent inside FMI calls (fmpy → gateway → pythonfmu → Python glue → numerics)
    against the time spent in the numerics (the direct engine's calls into the cores);
  - the master's own time outside those calls, for both engines.
Usage: .venv/bin/python benchmarks/cosim_vs_direct.py [--stop-time 20]
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from orchestrator.config.scenario import load_scenario
from orchestrator.run.runner import fmus_for, run_case

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop-time", type=float, default=20.0)
    parser.add_argument("--fmus", type=Path, default=ROOT / "build" / "fmus")
    args = parser.parse_args()
    base = load_scenario(ROOT / "scenarios" / "paper.toml").case("mobile")
    base = dataclasses.replace(
        base, master=dataclasses.replace(base.master, stop_time=args.stop_time)
    )
    fmus = fmus_for(base, args.fmus)
    print(
        f"paper case `mobile`, T = {args.stop_time:g} s, h = {base.master.step} s, "
        f"{base.master.scheme}, interpolate = {base.master.interpolate}"
    )
    print(
        f"{'n_cells':>8} {'FMI s':>7} {'direct s':>9} {'FMI/direct':>11} {'FMI calls s':>12} "
        f"{'numerics s':>11} {'calls/numerics':>15} {'master(FMI) s':>14} {'master(dir) s':>14}"
    )
    for n_cells in (200, 2000):
        case = dataclasses.replace(base, plant={**base.plant, "n_cells": n_cells})
        direct = run_case(case, "direct", direct_substeps=1)
        fmi = run_case(case, "fmi", fmus)
        assert direct.ok and fmi.ok, (direct.error, fmi.error)
        numerics = direct.slave_call_seconds  # the direct engine's calls are the numerics
        print(
            f"{n_cells:>8} {fmi.wall_seconds:>7.2f} {direct.wall_seconds:>9.2f} "
            f"{fmi.wall_seconds / direct.wall_seconds:>11.2f} {fmi.slave_call_seconds:>12.2f} "
            f"{numerics:>11.2f} {fmi.slave_call_seconds / numerics:>15.2f} "
            f"{fmi.wall_seconds - fmi.slave_call_seconds:>14.2f} "
            f"{direct.wall_seconds - numerics:>14.2f}"
        )


if __name__ == "__main__":
    main()
