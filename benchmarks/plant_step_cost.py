"""Plant cost per communication step at the default resolution and at 2000 and 20000 cells, in one run.

For each size (h = the scenario's step, dt = the plant's default dt_max, the paper's plant with
two moving, acting boxes whose actuation ramps), it prints:
  - the core's time per communication step (PlantCore.step + .outputs, in-process);
  - the kernel limit: two pre-factored tridiagonal solves per internal step, i.e. the time of
    `scipy.sparse.linalg.splu(M − (1 − 1/√2)·dt·A).solve`, twice, at the same n_cells and dt —
    what any implicit scheme with this matrix pays at least — and core / kernel;
  - the FMU's time per step (set θ, θ', u, doStep, get every output, through fmpy and the
    gateway) and FMU / core;
  - the delay history's memory;
and the ratio t(20000)/t(2000) of the core (the issue's target: ≤ 12, cells scale linearly).
Each time is the best of several blocks of steps (the machine is shared; the minimum is the
cost, the rest is noise). Usage:
.venv/bin/python benchmarks/plant_step_cost.py [--steps N] [--repeats R] [--fmu build/fmus/DpsPlant.fmu]
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np
import scipy.sparse.linalg as spla

from fmus.plant.config import PlantConfig
from fmus.plant.core import _D, PlantCore
from fmus.plant.space import mass_and_stiffness
from orchestrator.fmu.build import BuildOptions, build_fmu
from orchestrator.fmu.slave import FmuSlave

H = 0.01
DEFAULT = PlantConfig()
SIZES = tuple(dict.fromkeys((DEFAULT.n_cells, 2000, 20000)))


def inputs(k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """θ, θ', u, u̇ of step k: boxes drifting apart, actuation ramping (every input in use)."""
    t = k * H
    theta_dot = np.array([0.01, -0.01])
    return (
        np.array([0.2, 0.8]) + theta_dot * t,
        theta_dot,
        np.array([-0.5, -0.4]),
        np.array([0.01, -0.01]),
    )


def best_per_step(run_block, steps: int, repeats: int) -> float:
    """The fastest of `repeats` blocks of `steps` calls, per call [s]."""
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        run_block(steps)
        best = min(best, (time.perf_counter() - t0) / steps)
    return best


def time_core(n_cells: int, steps: int, repeats: int) -> tuple[float, int]:
    """Seconds per communication step of the core, and the history's bytes."""
    core = PlantCore(PlantConfig(n_cells=n_cells, dt_max=DEFAULT.dt_max))
    # Warm up until the history ring has wrapped once: first touches of its pages are set-up.
    k = 0
    for k in range(round(DEFAULT.delay.tau_max / H) + 5):
        core.step(k * H, H, *inputs(k))
    state = {"k": k + 1}

    def block(n: int) -> None:
        for _ in range(n):
            j = state["k"]
            core.step(j * H, H, *inputs(j))
            core.outputs()
            state["k"] = j + 1

    return best_per_step(block, steps, repeats), core.history_nbytes


def time_kernel(
    n_cells: int, steps: int, repeats: int, dt_max: float = DEFAULT.dt_max, h: float = H
) -> float:
    """Seconds per communication step h of two pre-factored tridiagonal solves per internal
    step (sparse LU of M − D·dt·A, dt = h / ⌈h / dt_max⌉)."""
    cfg = PlantConfig(n_cells=n_cells, dt_max=dt_max)
    m_internal = max(1, math.ceil(h / cfg.dt_max - 1e-9))
    dt = h / m_internal
    m, s = mass_and_stiffness(cfg.n_unknowns, cfg.dx)
    lu = spla.splu((m - (_D * dt) * (-cfg.a1 * s + cfg.a2 * m)).tocsc())
    b = np.random.default_rng(0).normal(size=cfg.n_unknowns)

    def block(n: int) -> None:
        for _ in range(n * m_internal):
            lu.solve(b)
            lu.solve(b)

    return best_per_step(block, steps, repeats)


def time_fmu(path: Path, n_cells: int, steps: int, repeats: int) -> float:
    """Seconds per step of the FMU: set θ, θ', u, u̇, doStep, get every output, as a master."""
    fmu = FmuSlave(path, "plant", logging_on=False)
    fmu.slave.setupExperiment(startTime=0.0)
    fmu.slave.enterInitializationMode()
    fmu.set_values({"n_cells": n_cells, "dt_max": DEFAULT.dt_max})
    fmu.slave.exitInitializationMode()
    ins = [fmu.vr[f"{n}[{i}]"] for n in ("theta", "theta_dot", "u") for i in (1, 2)]
    rate_refs = [fmu.vr["u[1]"], fmu.vr["u[2]"]]
    outs = [v.valueReference for v in fmu.md.modelVariables if v.causality == "output"]
    state = {"k": 0}

    def block(n: int) -> None:
        for _ in range(n):
            k = state["k"]
            theta, theta_dot, u, du = inputs(k)
            fmu.slave.setReal(ins, [*theta, *theta_dot, *u])
            fmu.slave.setRealInputDerivatives(rate_refs, [1, 1], list(du))
            fmu.slave.doStep(k * H, H)
            fmu.slave.getReal(outs)
            state["k"] = k + 1

    block(round(DEFAULT.delay.tau_max / H) + 5)
    per = best_per_step(block, steps, repeats)
    fmu.free()
    return per


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--fmu", type=Path, default=None)
    args = parser.parse_args()
    fmu = args.fmu or build_fmu("plant", BuildOptions(), Path("build/fmus"))
    rows = []
    for n in SIZES:
        steps = args.steps if n < 10000 else max(10, args.steps // 4)
        core, nbytes = time_core(n, steps, args.repeats)
        kernel = time_kernel(n, steps, args.repeats)
        via = time_fmu(fmu, n, steps, args.repeats)
        rows.append((n, core, kernel, via, nbytes))
    print(
        f"plant cost per communication step, h = {H} s, dt_max = {DEFAULT.dt_max} s "
        f"(default n_cells = {DEFAULT.n_cells})"
    )
    print(
        f"{'n_cells':>8} {'core ms':>9} {'kernel ms':>10} {'core/kernel':>12} {'FMU ms':>9} "
        f"{'FMU/core':>9} {'history MiB':>12}"
    )
    for n, core, kernel, via, nbytes in rows:
        print(
            f"{n:>8} {core * 1e3:>9.3f} {kernel * 1e3:>10.3f} {core / kernel:>12.2f} "
            f"{via * 1e3:>9.3f} {via / core:>9.2f} {nbytes / 2**20:>12.2f}"
        )
    by_n = {n: core for n, core, *_ in rows}
    ratio = by_n[20000] / by_n[2000]
    print(f"t(20000)/t(2000) of the core: {ratio:.2f} (cells ×10; target ≤ 12)")


if __name__ == "__main__":
    main()
