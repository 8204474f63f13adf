"""The plant's sine basis: the DST-I, the eigenpairs of M and S, the batched box drive, and the
spectral TR-BDF2 against an independent physical-space solve (sparse LU, box by box)."""

from __future__ import annotations

import itertools
import math
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import scipy.fft
import scipy.sparse.linalg as spla

from fmus.plant import space
from fmus.plant.config import PlantConfig
from fmus.plant.core import _BDF_A, _BDF_B, _D, _GAMMA, PlantCore
from fmus.plant.delay import ConstantDelay, SineDelay
from fmus.plant.space import (
    box_drive,
    box_load,
    choose_rfft,
    dst1,
    mass_and_stiffness,
    mass_matvec,
    padded,
    point_values,
    probe_field,
    rfft,
    sine_eigenvalues,
    stiffness_matvec,
)


@pytest.mark.parametrize("n", [1, 2, 7, 199, 256, 997, 1999])
def test_dst1_matches_scipy(n):
    x = np.random.default_rng(n).normal(size=(3, n))
    ref = scipy.fft.dst(x, type=1, axis=-1) / 2.0  # scipy's DST-I carries a factor 2
    got = dst1(x)
    assert np.max(np.abs(got - ref)) < 1e-13 * np.max(np.abs(ref))
    # Its own inverse up to 2/(n + 1).
    assert np.max(np.abs(dst1(got) * 2.0 / (n + 1) - x)) < 1e-13 * np.max(np.abs(x))


def test_the_transform_is_numpys_rfft_to_the_bit():
    """The plant's rfft (numpy's gufunc, called directly where it matches) gives
    np.fft.rfft's numbers exactly: one row, a batch of rows, a row of a batch."""
    if int(np.__version__.split(".")[0]) >= 2:  # numpy 2 has the gufunc: it is the one used
        assert rfft is not space._numpy_rfft
    rng = np.random.default_rng(5)
    for shape in [(2400,), (2, 2400), (3, 62), (1, 16)]:
        z = rng.normal(size=shape)
        out = np.empty((*shape[:-1], shape[-1] // 2 + 1), dtype=complex)
        rfft(z, out)
        assert np.array_equal(out, np.fft.rfft(z))
        if len(shape) == 2:
            row = np.empty(shape[-1] // 2 + 1, dtype=complex)
            rfft(z[-1], row)
            assert np.array_equal(row, np.fft.rfft(z[-1]))


class _Wrong:
    """A private gufunc that does something else (as a later numpy's might)."""

    @staticmethod
    def rfft_n_even(z, fct, out):
        out[...] = 0.0
        return out


class _Raising:
    @staticmethod
    def rfft_n_even(z, fct, out):
        raise TypeError("takes other arguments")


@pytest.mark.parametrize("module", [None, object(), _Wrong, _Raising])
def test_without_a_matching_private_gufunc_the_public_rfft_is_used(module):
    fn = choose_rfft(module)
    z = np.random.default_rng(2).normal(size=(2, 40))
    out = np.empty((2, 21), dtype=complex)
    fn(z, out)
    assert np.array_equal(out, np.fft.rfft(z))


@pytest.mark.parametrize("n_cells", [40, 201])
def test_sine_vectors_diagonalise_mass_and_stiffness(n_cells):
    dx = 1.0 / n_cells
    mu, sigma = sine_eigenvalues(n_cells, dx)
    j = np.arange(1, n_cells)
    for k in (1, 2, n_cells // 3, n_cells - 1):
        v = np.sin(np.pi * j * k / n_cells)
        assert np.allclose(mass_matvec(v, dx), mu[k - 1] * v, rtol=0, atol=1e-14)
        assert np.allclose(stiffness_matvec(v, dx), sigma[k - 1] * v, rtol=0, atol=1e-9)


def reference_drive(theta, u, row, n_rows, eps, dx, n_cells):
    """The drive rows box by box with `box_load` (the per-box exact integrals)."""
    out = np.zeros((n_rows, n_cells - 1))
    for s in range(theta.shape[0]):
        for th, ui in zip(theta[s], u[s], strict=True):
            lo, g = box_load(th, eps, dx, n_cells)
            out[row[s], lo : lo + g.size] += g * ui
    return out


@pytest.mark.parametrize(
    ("n_cells", "eps"), [(29, 0.035), (40, 0.035), (41, 0.035), (200, 0.035), (3, 0.4), (7, 0.3)]
)
def test_batched_drive_equals_the_boxes_one_by_one(n_cells, eps):
    """Boxes anywhere, also across and beyond both ends, overlapping, and summed into rows;
    boxes wider than the domain's cells too."""
    rng = np.random.default_rng(n_cells)
    dx = 1.0 / n_cells
    for trial in range(100):
        theta = rng.uniform(-0.1, 1.1, (4, 3))
        if trial % 4 == 0:  # edges exactly on the ends and on nodes
            theta[0] = (0.0, 1.0, eps)
            theta[1] = (1.0 - eps, 5 * dx + eps, 0.5)
        if trial % 4 == 1:  # far beyond the ends (wholly outside: no load)
            theta[2] = (-1e300, 1e300, -3.0)
        u = rng.normal(size=(4, 3))
        row = np.array([0, 0, 1, 2])
        got = box_drive(theta, u, row, 3, eps, dx, n_cells)
        ref = padded(reference_drive(theta, u, row, 3, eps, dx, n_cells))
        # Rounding only, on the scale of the summed edge steps dx·Σ|u|.
        assert np.max(np.abs(got - ref)) < 1e-14 * dx * np.abs(u).sum()


def test_readings_are_the_box_loads_against_the_field():
    """y from the P1 field's antiderivative at both edges equals g(θ)·w, box by box."""
    n_cells, eps = 157, 0.035
    dx = 1.0 / n_cells
    w = np.random.default_rng(3).normal(size=n_cells - 1)
    full = np.concatenate(([0.0], w, [0.0]))
    theta = np.array([-0.02, 0.01, 0.2, 0.5 + dx / 3, 0.99, 1.03])
    ref = []
    for th in theta:
        lo, g = box_load(th, eps, dx, n_cells)
        ref.append(g @ w[lo : lo + g.size])
    n = theta.size
    xs = np.concatenate((theta - eps, theta + eps, [0.0, 0.3, 1.0, 1.2]))
    values, integrals = probe_field(full, dx, xs, 2 * n)
    assert np.max(np.abs(integrals[n:] - integrals[:n] - np.array(ref))) < 1e-15
    assert np.array_equal(values, point_values(w, dx, xs))


class PhysicalReference:
    """The plant by TR-BDF2 on the nodal values with sparse LU and box-by-box loads: the same
    semi-discretisation, solved without the sine basis (no predictor: τ ≥ dt here)."""

    def __init__(self, cfg: PlantConfig) -> None:
        self.cfg = cfg
        self.dx = cfg.dx
        self.nodes = np.arange(1, cfg.n_cells) * self.dx
        m, s = mass_and_stiffness(cfg.n_unknowns, self.dx)
        self.m = m
        self.a = -cfg.a1 * s + cfg.a2 * m
        self.times = [0.0]
        self.fields = [cfg.history(0.0, self.nodes, cfg.l)]

    def past(self, td):
        if td <= 0.0:
            return self.cfg.history(td, self.nodes, self.cfg.l)
        return np.array([np.interp(td, self.times, col) for col in np.array(self.fields).T])

    def forcing(self, s, t, theta, theta_dot, u, u_rate):
        g = np.zeros(self.cfg.n_unknowns)
        for th, thd, ui, dui in zip(theta, theta_dot, u, u_rate, strict=True):
            lo, vals = box_load(th + thd * (s - t), self.cfg.eps, self.dx, self.cfg.n_cells)
            g[lo : lo + vals.size] += vals * (ui + dui * (s - t))
        td = s - self.cfg.delay(s)
        return g + self.cfg.a3 * (self.m @ self.past(td))

    def step(self, t, h, theta, theta_dot, u, u_rate):
        m = max(1, math.ceil(h / self.cfg.dt_max - 1e-9))
        dt = h / m
        lu = spla.splu((self.m - (_D * dt) * self.a).tocsc())
        for j in range(m):
            s0, s1 = t + j * dt, t + (j + 1) * dt
            f0, fg, f1 = (
                self.forcing(s, t, theta, theta_dot, u, u_rate) for s in (s0, s0 + _GAMMA * dt, s1)
            )
            w0 = self.fields[-1]
            wg = lu.solve(self.m @ w0 + (_D * dt) * (self.a @ w0 + f0 + fg))
            w1 = lu.solve(self.m @ (_BDF_A * wg - _BDF_B * w0) + (_D * dt) * f1)
            self.times.append(s1)
            self.fields.append(w1)


@pytest.mark.parametrize("delay", [ConstantDelay(0.3), SineDelay(0.4, 0.1, 2.0)])
def test_spectral_steps_equal_the_physical_space_solve(delay):
    """Moving boxes, ramped u, the history φ and then the stored past: the sine-basis stepper
    reproduces the nodal TR-BDF2 to rounding (both sides of t − τ(t) = t0 are crossed)."""
    cfg = PlantConfig(n_cells=64, dt_max=0.02, delay=delay, a3=0.4)
    core, ref = PlantCore(cfg), PhysicalReference(cfg)
    theta, theta_dot = np.array([0.2, 0.8]), np.array([0.3, -0.25])
    for k in range(60):
        t, h = 0.05 * k, 0.05
        u, du = np.array([-2.0 + 0.1 * k, 1.5]), np.array([0.5, -0.3])
        core.step(t, h, theta, theta_dot, u, du)
        ref.step(t, h, theta, theta_dot, u, du)
        theta = theta + theta_dot * h
        theta_dot = -theta_dot if k % 10 == 9 else theta_dot
    err = np.max(np.abs(core.field - ref.fields[-1]))
    print(
        f"{delay}: max |spectral − nodal| = {err:.2e}, max |w| = {np.max(np.abs(core.field)):.3f}"
    )
    assert err < 1e-12 * np.max(np.abs(ref.fields[-1]))
    out = core.outputs()
    w = ref.fields[-1]
    assert out.w_norm == pytest.approx(math.sqrt(w @ (ref.m @ w)), rel=1e-12)


def test_delay_shorter_than_the_step_is_predicted_and_corrected():
    """τ < dt: the delayed term lies inside the step (predictor, one correction); the mode rate
    is still the Lambert-W one and the error falls as dt²."""
    from fmus.plant.core import mode_growth_rate
    from fmus.plant.history import ModeHistory

    a1, a2, a3, tau = 0.02, 0.1, -1.5, 0.004
    lam = mode_growth_rate(a1, a2, a3, 1.0, 1, tau).real
    errs = []
    for dt in (0.04, 0.02, 0.01, 0.005):
        cfg = PlantConfig(
            a1=a1,
            a2=a2,
            a3=a3,
            delay=ConstantDelay(tau),
            history=ModeHistory(1.0, lam, 1),
            n_cells=400,
            dt_max=dt,
        )
        core = PlantCore(cfg)
        zero = np.zeros(2)
        for j in range(round(2.0 / dt)):
            core.step(j * dt, dt, zero + 0.5, zero, zero)
        exact = math.exp(lam * 2.0) * math.sqrt(0.5)
        errs.append(abs(core.outputs().w_norm - exact) / exact)
    orders = [math.log2(a / b) for a, b in itertools.pairwise(errs)]
    print(f"τ = {tau} < dt: errors {errs}, orders {orders}")
    assert errs[-1] < 1e-4
    assert min(orders) > 1.7


def test_the_run_time_path_imports_no_scipy():
    """Both models (their tables, configs and cores), stepped and read, leave scipy unimported."""
    code = textwrap.dedent(
        """
        import sys
        import numpy as np
        from fmus.agents.model import AgentsModel
        from fmus.plant.model import PlantModel
        plant, agents = PlantModel({"n": 2, "K": 11}), AgentsModel({"n": 2})
        agents.set_parameters({"v_max": 0.01, "f_max": 0.001})
        plant.initialize()
        agents.initialize()
        sensed = plant.layout.vrs(["y[1]", "y[2]", "w_minus[1]", "w_minus[2]", "w_plus[1]", "w_plus[2]"])
        moved = agents.layout.vrs(["theta[1]", "theta[2]", "theta_dot[1]", "theta_dot[2]", "u[1]", "u[2]"])
        for k in range(300):
            agents.set_real(agents.layout.vrs(["y[1]", "y[2]", "w_minus[1]", "w_minus[2]", "w_plus[1]", "w_plus[2]"]), plant.get_real(sensed))
            plant.set_real(plant.layout.vrs(["theta[1]", "theta[2]", "theta_dot[1]", "theta_dot[2]", "u[1]", "u[2]"]), agents.get_real(moved))
            plant.step(k * 0.01, 0.01)
            agents.step(k * 0.01, 0.01)
        loaded = sorted(m for m in sys.modules if m.split(".")[0] == "scipy")
        print(loaded)
        assert not loaded, loaded
        """
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr
