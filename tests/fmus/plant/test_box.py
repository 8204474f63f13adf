"""The box b(x;θ): exact load and reading, continuity across nodes, dy/dθ, the walls, motion."""

from __future__ import annotations

import numpy as np
import pytest

from fmus.plant.config import PlantConfig
from fmus.plant.core import PlantCore
from fmus.plant.history import TableHistory
from fmus.plant.space import box_load, point_values


def reading(core: PlantCore, theta: float) -> float:
    core.set_positions(np.array([theta, 0.5]))
    return float(core.outputs().y[0])


@pytest.fixture
def core() -> PlantCore:
    """A plant (coarse grid, so boxes cross nodes often) with the paper's history at t = 0."""
    return PlantCore(PlantConfig(n_cells=40))


def test_reading_is_continuous_across_nodes(core):
    dx = core.dx
    # θ steps of dx/1000 across several node crossings of both box edges.
    thetas = np.linspace(0.3, 0.3 + 3 * dx, 3001)
    ys = np.array([reading(core, t) for t in thetas])
    jumps = np.abs(np.diff(ys))
    slope_bound = 2 * np.max(np.abs(core.field)) * (thetas[1] - thetas[0])
    assert jumps.max() <= slope_bound


def test_derivative_of_reading_is_edge_difference(core):
    h = 1e-6
    for theta in np.linspace(0.05, 0.95, 37):
        dydt = (reading(core, theta + h) - reading(core, theta - h)) / (2 * h)
        out = core.outputs()
        core.set_positions(np.array([theta, 0.5]))
        out = core.outputs()
        assert dydt == pytest.approx(out.w_plus[0] - out.w_minus[0], abs=1e-6)


def test_reading_is_the_exact_integral_of_the_discrete_field(core):
    for theta in (0.2, 0.2137, 0.5 + core.dx / 3):
        xs = np.linspace(theta - core.cfg.eps, theta + core.cfg.eps, 200001)
        ref = np.trapezoid(point_values(core.field, core.dx, xs), xs)
        assert reading(core, theta) == pytest.approx(ref, rel=1e-8)


@pytest.mark.parametrize("theta", [0.01, -0.02, 0.99, 1.03])
def test_box_beyond_the_ends_acts_on_the_part_inside(core, theta):
    eps = core.cfg.eps
    lo, hi = max(0.0, theta - eps), min(1.0, theta + eps)
    xs = np.linspace(lo, hi, 200001) if hi > lo else np.array([lo, lo])
    ref = np.trapezoid(point_values(core.field, core.dx, xs), xs)
    assert reading(core, theta) == pytest.approx(ref, rel=1e-7, abs=1e-12)
    # The actuation load integrates the inside part of the box: Σ g_j ≈ |box ∩ (0, l)| minus
    # the two edge half-cells, where the Dirichlet hats are missing.
    _j, g = box_load(theta, eps, core.dx, core.cfg.n_cells)
    assert np.all(g >= 0) and g.sum() <= (hi - lo) + 1e-15


def test_outside_domain_is_warned_once(core):
    w1 = core.set_positions(np.array([1.2, 0.5]))
    w2 = core.set_positions(np.array([1.3, 0.5]))
    assert len(w1) == 1 and "theta[1]" in w1[0] and "outside" in w1[0]
    assert w2 == []


def test_two_point_sensor_option():
    core = PlantCore(PlantConfig(sensor="two_point"))
    core.set_positions(np.array([0.2, 0.8]))
    out = core.outputs()
    assert np.allclose(out.y, 0.035 * (out.w_minus + out.w_plus), rtol=0, atol=0)
    exact = PlantCore(PlantConfig())
    exact.set_positions(np.array([0.2, 0.8]))
    # The two-point rule is the trapezoid rule on the box: its error is ≤ (2ε)³/12·max|w''|.
    w = exact.field
    curv = np.max(np.abs(np.diff(w, 2))) / exact.dx**2
    bound = (2 * 0.035) ** 3 / 12 * curv
    assert np.all(np.abs(out.y - exact.outputs().y) <= bound)
    assert np.any(np.abs(out.y - exact.outputs().y) > 1e-3 * bound)


def test_moving_box_inside_a_step():
    """One step with θ' moves the box continuously; it matches many short steps, not a held box."""
    cfg = PlantConfig(dt_max=0.001)
    u = np.array([-5.0, 3.0])
    th0, thd = np.array([0.2, 0.8]), np.array([0.5, -0.4])
    one = PlantCore(cfg)
    one.step(0.0, 0.1, th0, thd, u)
    many = PlantCore(cfg)
    for k in range(100):
        many.step(k * 0.001, 0.001, th0 + thd * k * 0.001, thd, u)
    held = PlantCore(cfg)
    held.step(0.0, 0.1, th0, np.zeros(2), u)
    assert np.allclose(one.theta_box, th0 + thd * 0.1)
    diff_many = np.max(np.abs(one.field - many.field))
    diff_held = np.max(np.abs(one.field - held.field))
    assert diff_many < 1e-12
    assert diff_held > 1e-4


def test_large_steps_are_stable_on_rough_data():
    """L-stability: pure diffusion of a step profile with dt ≫ dx²/a1 decays without ringing."""
    xs = np.linspace(0, 1, 11)
    step = np.where((xs > 0.3) & (xs < 0.6), 1.0, 0.0)
    hist = TableHistory(times=(-3.0, 0.0), xs=tuple(xs), values=(tuple(step), tuple(step)))
    cfg = PlantConfig(a2=0.0, a3=0.0, history=hist, n_cells=2000, dt_max=1.0)
    core = PlantCore(cfg)
    norms = [core.outputs().w_norm]
    for k in range(20):
        core.step(float(k), 1.0, np.array([0.2, 0.8]), np.zeros(2), np.zeros(2))
        norms.append(core.outputs().w_norm)
        assert core.field.min() > -1e-3 * core.field.max()
    assert np.all(np.diff(norms) < 0)


def test_actuation_ramp_inside_a_step():
    """u + u̇·s inside one step equals many short steps with u updated, not a held u."""
    cfg = PlantConfig(dt_max=0.001)
    th, u0, du = np.array([0.2, 0.8]), np.array([-2.0, 1.0]), np.array([4.0, -3.0])
    one = PlantCore(cfg)
    one.step(0.0, 0.1, th, np.zeros(2), u0, du)
    many = PlantCore(cfg)
    for k in range(100):
        many.step(k * 0.001, 0.001, th, np.zeros(2), u0 + du * k * 0.001, du)
    held = PlantCore(cfg)
    held.step(0.0, 0.1, th, np.zeros(2), u0)
    assert np.max(np.abs(one.field - many.field)) < 1e-12
    assert np.max(np.abs(one.field - held.field)) > 1e-5
