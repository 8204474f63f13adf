"""Plant cost per communication step (h = 0.01 s) at n_cells = 200, 2000, 20000, in one run.

Prints, for each size: the in-process core's time per step, the FMU's (through fmpy and the
gateway), their ratio, the ratio to the smallest size, and the delay history's memory.
Usage: .venv/bin/python benchmarks/plant_step_cost.py [--steps N] [--fmu build/fmus/DpsPlant.fmu]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from fmus.plant.config import PlantConfig
from fmus.plant.core import PlantCore
from orchestrator.fmu.build import BuildOptions, build_fmu
from orchestrator.fmu.slave import FmuInstance

H = 0.01
SIZES = (200, 2000, 20000)


def time_core(n_cells: int, steps: int) -> tuple[float, int]:
    """Seconds per step of the core with the paper's case and a moving, acting box."""
    core = PlantCore(PlantConfig(n_cells=n_cells, dt_max=H))
    th, thd, u = np.array([0.2, 0.8]), np.array([0.01, -0.01]), np.array([-0.5, -0.5])
    # Warm up until the history ring has wrapped once: first touches of its pages are set-up.
    warm = round(2.0 / H) + 5
    for k in range(warm):
        core.step(k * H, H, th + thd * k * H, thd, u)
    t0 = time.perf_counter()
    for k in range(warm, warm + steps):
        core.step(k * H, H, th + thd * k * H, thd, u)
        core.outputs()
    return (time.perf_counter() - t0) / steps, core.history_nbytes


def time_fmu(path: Path, n_cells: int, steps: int) -> float:
    """Seconds per step of the FMU: set θ, θ', u, doStep, get every output, as a master does."""
    fmu = FmuInstance(path, "plant", logging_on=False)
    fmu.slave.setupExperiment(startTime=0.0)
    fmu.slave.enterInitializationMode()
    fmu.set({"n_cells": n_cells, "dt_max": H})
    fmu.slave.exitInitializationMode()
    ins = [
        fmu.vr[n] for n in ("theta[1]", "theta[2]", "theta_dot[1]", "theta_dot[2]", "u[1]", "u[2]")
    ]
    outs = [v.valueReference for v in fmu.md.modelVariables if v.causality == "output"]
    warm = round(2.0 / H) + 5
    for k in range(warm + steps):
        if k == warm:
            t0 = time.perf_counter()
        fmu.slave.setReal(ins, [0.2 + 0.01 * k * H, 0.8 - 0.01 * k * H, 0.01, -0.01, -0.5, -0.5])
        fmu.slave.doStep(k * H, H)
        fmu.slave.getReal(outs)
    per = (time.perf_counter() - t0) / steps
    fmu.free()
    return per


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--fmu", type=Path, default=None)
    args = parser.parse_args()
    fmu = args.fmu or build_fmu("plant", BuildOptions(), Path("build/fmus"))
    rows = []
    for n in SIZES:
        steps = args.steps
        core, nbytes = time_core(n, steps)
        via = time_fmu(fmu, n, steps)
        rows.append((n, core, via, nbytes))
    base = rows[0][1]
    print(f"plant cost per communication step, h = {H} s, dt_max = {H} s (one internal step)")
    print(
        f"{'n_cells':>8} {'core ms':>9} {'FMU ms':>9} {'FMU/core':>9} {'core/core200':>13} {'history MiB':>12}"
    )
    for n, core, via, nbytes in rows:
        print(
            f"{n:>8} {core * 1e3:>9.3f} {via * 1e3:>9.3f} {via / core:>9.2f} {core / base:>13.2f} {nbytes / 2**20:>12.2f}"
        )


if __name__ == "__main__":
    main()
