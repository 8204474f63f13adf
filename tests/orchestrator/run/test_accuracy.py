"""The default resolution against converged values: the cheap part of benchmarks/accuracy_study.py.

The paper's worst case for the spatial error, `mobile_as_printed` (the agents move most), over
its first 5 s: ladders in cells and in steps show second order, Richardson extrapolation gives
the converged ‖w(5)‖ and θ(5), and the defaults of scenarios/paper.toml, run through the FMI
master, must be within 1e-4 (‖w‖, relative) and 5e-5 (θ) of them. The ladders run on the
direct engine with one coupling step per h, the FMI master's arithmetic bit for bit (checked
here on the defaults).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from helpers import PAPER, observed_order

from orchestrator.config.scenario import load_scenario
from orchestrator.run.runner import run_case, value_at

T = 5.0
COLUMNS = ("w_norm", "theta[1]", "theta[2]")


def values(case, engine: str, fmus=None) -> np.ndarray:
    run = (
        run_case(case, "fmi", fmus)
        if engine == "fmi"
        else run_case(case, "direct", direct_substeps=1)
    )
    assert run.ok, run.error
    return np.array([value_at(run.result, c, T) for c in COLUMNS])


def resolved(case, n_cells: int, h: float):
    return dataclasses.replace(
        case,
        plant={**case.plant, "n_cells": n_cells, "dt_max": h},
        master=dataclasses.replace(case.master, step=h, stop_time=T),
    )


def test_the_defaults_are_within_the_target_of_the_converged_solution(paper_fmus):
    base = load_scenario(PAPER).case("mobile_as_printed")
    n_def, h_def = int(base.plant["n_cells"]), base.master.step
    assert float(base.plant["dt_max"]) == h_def  # one internal step per communication step
    space = [values(resolved(base, n, h_def), "direct") for n in (n_def // 2, n_def, 2 * n_def)]
    steps = [values(resolved(base, n_def, h), "direct") for h in (2 * h_def, h_def, h_def / 2)]
    for name, ladder in (("space", space), ("time", steps)):
        d0, d1 = np.abs(ladder[0] - ladder[1]), np.abs(ladder[1] - ladder[2])
        orders = [observed_order([d0[k], d1[k]])[0] for k in range(len(COLUMNS))]
        print(f"{name}: observed orders of ‖w(5)‖, θ1(5), θ2(5): {[f'{p:.2f}' for p in orders]}")
        assert all(1.8 < p < 2.5 for p in orders), orders
    # Richardson with order 2 in each direction; v* = v(∞, h) + v(N, 0) − v(N, h).
    v_space = space[2] + (space[2] - space[1]) / 3.0
    v_time = steps[2] + (steps[2] - steps[1]) / 3.0
    converged = v_space + v_time - space[1]
    default_fmi = values(
        dataclasses.replace(base, master=dataclasses.replace(base.master, stop_time=T)),
        "fmi",
        paper_fmus,
    )
    assert np.array_equal(default_fmi, space[1])  # the FMI master computes the same numbers
    err_w = abs(default_fmi[0] - converged[0]) / converged[0]
    err_theta = float(np.max(np.abs(default_fmi[1:] - converged[1:])))
    print(
        f"defaults (n_cells = {n_def}, h = dt_max = {h_def}): ‖w(5)‖ rel error {err_w:.2e}, "
        f"θ(5) abs error {err_theta:.2e}; converged ‖w(5)‖ = {converged[0]:.9f}"
    )
    assert err_w < 1e-4 and err_theta < 5e-5
    # The old default grid (200 cells) misses the target by far: the test can fail.
    coarse = values(resolved(base, 200, h_def), "direct")
    assert abs(coarse[0] - converged[0]) / converged[0] > 1e-4
