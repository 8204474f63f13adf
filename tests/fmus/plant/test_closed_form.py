"""The plant core against closed forms: the Lambert-W growth rate of a single mode."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from helpers import observed_order, scalar_dde

from fmus.plant.config import PlantConfig
from fmus.plant.core import PlantCore, mode_growth_rate
from fmus.plant.delay import ConstantDelay, SineDelay
from fmus.plant.history import ModeHistory

# (a1, a2, a3, tau): the paper's coefficients, a strongly delayed case, and no delay term.
CASES = {
    "paper": (0.003, 0.01, 0.01, 2.0),
    "strong_delay": (0.02, 0.1, 0.4, 0.7),
    "no_delay": (0.01, 0.05, 0.0, 1.0),
}


def run_mode(a1, a2, a3, tau, k, n_cells, dt, t_end, amp=1.0):
    """‖w(t)‖ of the plant from the exact mode history, u = 0, at the internal steps."""
    lam = mode_growth_rate(a1, a2, a3, 1.0, k, tau).real
    cfg = PlantConfig(
        a1=a1,
        a2=a2,
        a3=a3,
        delay=ConstantDelay(tau),
        history=ModeHistory(amp, lam, k),
        n_cells=n_cells,
        dt_max=dt,
    )
    core = PlantCore(cfg)
    n = round(t_end / dt)
    zero = np.zeros(cfg.n_agents)
    ts = np.arange(n + 1) * dt
    norms = [core.outputs().w_norm]
    for j in range(n):
        core.step(j * dt, dt, zero + 0.5, zero, zero)
        norms.append(core.outputs().w_norm)
    exact = amp * np.exp(lam * ts) * math.sqrt(0.5)
    return ts, np.array(norms), exact, lam


def test_lambert_w_root_solves_the_characteristic_equation():
    for a1, a2, a3, tau in CASES.values():
        for k in (1, 3):
            lam = mode_growth_rate(a1, a2, a3, 1.0, k, tau)
            c = -a1 * (k * math.pi) ** 2 + a2
            assert abs(lam - (c + a3 * np.exp(-lam * tau))) < 1e-12
            assert abs(lam.imag) < 1e-14


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("k", [1, 3])
def test_mode_norm_matches_closed_form(case, k):
    a1, a2, a3, tau = CASES[case]
    ts, num, exact, lam = run_mode(a1, a2, a3, tau, k, n_cells=400, dt=0.01, t_end=3 * tau + 1)
    rel = np.max(np.abs(num - exact) / exact)
    print(f"{case} k={k}: λ = {lam:.6f}, max rel error of ‖w‖ = {rel:.2e}")
    # Both grids' errors are O(dx²) + O(dt²); (kπ·dx)²/12 ≈ 5e-4 for k = 3 here.
    assert rel < 2e-3 if k == 3 else rel < 3e-4
    # The growth is the mode's, not a neighbour's: fit the slope over the last τ.
    tail = ts > ts[-1] - tau
    slope = np.polyfit(ts[tail], np.log(num[tail]), 1)[0]
    assert abs(slope - lam) < 1e-3 * max(1.0, abs(lam))


@pytest.mark.parametrize("case", ["strong_delay", "no_delay"])
def test_space_convergence_order(case):
    a1, a2, a3, tau = CASES[case]
    errs = []
    for n_cells in (50, 100, 200, 400):
        _, num, exact, _ = run_mode(a1, a2, a3, tau, 3, n_cells, dt=0.002, t_end=2 * tau)
        errs.append(float(np.max(np.abs(num - exact) / exact)))
    orders = observed_order(errs)
    print(
        f"space ({case}, k=3): errors {[f'{e:.2e}' for e in errs]}, orders {[f'{o:.2f}' for o in orders]}"
    )
    assert min(orders) > 1.8


@pytest.mark.parametrize("case", ["strong_delay", "paper"])
def test_time_convergence_order(case):
    a1, a2, a3, tau = CASES[case]
    t_end = 2 * tau + 0.5
    finals = []
    for dt in (0.1, 0.05, 0.025, 0.0125, 0.00625):
        _, num, _, _ = run_mode(a1, a2, a3, tau, 1, 200, dt=dt, t_end=t_end)
        finals.append(num[-1])
    diffs = [abs(a - b) for a, b in itertools.pairwise(finals)]
    orders = observed_order(diffs)
    print(
        f"time ({case}, k=1): successive differences {[f'{d:.2e}' for d in diffs]}, orders {[f'{o:.2f}' for o in orders]}"
    )
    assert min(orders) > 1.8


def test_time_varying_delay_against_independent_scalar_solve():
    """A mode stays a mode for any τ(t): compare with an RK4 solve of the scalar DDE."""
    a1, a2, a3 = 0.01, 0.05, -0.25
    k, n_cells = 1, 400
    delay = SineDelay(tau0=2.0, amp=0.5, omega=1.0)
    dx = 1.0 / n_cells
    # The P1 eigenvalue of the nodal mode, so that only the time discretisation differs.
    kh = k * math.pi * dx
    mu_h = -a1 * 6.0 / dx**2 * (1 - math.cos(kh)) / (2 + math.cos(kh)) + a2
    norm_h = math.sqrt(0.5 * (2 + math.cos(kh)) / 3)
    cfg = PlantConfig(
        a1=a1,
        a2=a2,
        a3=a3,
        delay=delay,
        history=ModeHistory(1.0, -0.05, k),
        n_cells=n_cells,
        dt_max=0.01,
    )
    core = PlantCore(cfg)
    zero = np.zeros(2)
    t_end = 12.0
    n = round(t_end / 0.05)
    norms = [core.outputs().w_norm]
    for j in range(n):
        core.step(j * 0.05, 0.05, zero + 0.5, zero, zero)
        norms.append(core.outputs().w_norm)
    ts_ref, q = scalar_dde(mu_h, a3, delay, lambda s: math.exp(-0.05 * s), t_end, 1e-3)
    ref = np.abs(np.interp(np.arange(n + 1) * 0.05, ts_ref, q)) * norm_h
    err = np.max(np.abs(np.array(norms) - ref))
    # With τ held at 2 the answer differs by far more than the error: the variation matters.
    const = PlantCore(
        PlantConfig(
            a1=a1,
            a2=a2,
            a3=a3,
            delay=ConstantDelay(2.0),
            history=ModeHistory(1.0, -0.05, k),
            n_cells=n_cells,
            dt_max=0.01,
        )
    )
    for j in range(n):
        const.step(j * 0.05, 0.05, zero + 0.5, zero, zero)
    effect = abs(const.outputs().w_norm - norms[-1])
    print(
        f"τ = 2 + 0.5 sin t: max |‖w‖ − scalar DDE| = {err:.2e}; effect of the variation {effect:.2e}"
    )
    assert err < 2e-5
    assert effect > 100 * err


def test_time_varying_delay_against_finer_solve():
    """The paper's history with τ = 2 + 0.5 sin t: dt = 0.01 against dt = 0.00125 on one grid."""
    base = dict(delay=SineDelay(2.0, 0.5, 1.0), a3=-0.3, n_cells=200)
    norms = []
    for dt in (0.02, 0.01, 0.005, 0.0025):
        core = PlantCore(PlantConfig(dt_max=dt, **base))
        zero = np.zeros(2)
        for j in range(round(8.0 / 0.04)):
            core.step(j * 0.04, 0.04, zero + 0.5, zero, zero)
        norms.append(core.field.copy())
    diffs = [float(np.max(np.abs(a - b))) for a, b in itertools.pairwise(norms)]
    orders = observed_order(diffs)
    print(f"paper history, τ = 2 + 0.5 sin t: differences {diffs}, orders {orders}")
    assert min(orders) > 1.7
    assert diffs[-1] < 1e-6
