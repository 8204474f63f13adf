"""The agents' exact step against independent high-accuracy solves (solve_ivp, rtol 1e-12, with
events for the walls and limits), for every guidance law, with ramped inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from fmus.agents.config import AgentsConfig
from fmus.agents.core import AgentsCore, expm, system_matrices
from fmus.agents.laws import field_force, field_force_coefficients

MOBILE = ("theorem1", "theorem1_as_printed", "corollary1", "corollary1_as_printed")
H = 0.01
TOL = 1e-10


def test_expm_matches_scipy():
    rng = np.random.default_rng(0)
    m, k, d = rng.uniform(0.1, 3, 6), rng.uniform(0, 2, 6), rng.uniform(0, 5, 6)
    a = system_matrices(m, k, d)
    for delta in (1e-3, 0.01, 0.3, 7.0):
        got = expm(a * delta)
        for i in range(6):
            ref = scipy.linalg.expm(a[i] * delta)
            assert np.max(np.abs(got[i] - ref)) < 1e-13 * max(1.0, np.max(np.abs(ref)))


@pytest.mark.parametrize("law", MOBILE)
@pytest.mark.parametrize("radius", [math.inf, 0.3])
def test_field_force_is_the_exact_quadratic(law, radius):
    cfg = AgentsConfig(law=law, R=radius, **three())
    rng = np.random.default_rng(1)
    theta = np.array([0.2, 0.45, 0.8])
    ins = [rng.normal(size=3) for _ in range(6)]
    f0, f1, f2 = field_force_coefficients(cfg, theta, *ins)
    assert np.array_equal(f0, field_force(cfg, theta, *ins[:3]))
    for s in (0.0, 0.003, 0.01, 0.7):
        moved = [x + dx * s for x, dx in zip(ins[:3], ins[3:], strict=True)]
        ref = field_force(cfg, theta, *moved)
        assert np.allclose(f0 + f1 * s + f2 * s * s, ref, rtol=1e-13, atol=1e-15)


def three() -> dict:
    n = 3
    return dict(
        m=(1.0, 0.7, 1.3),
        k=(0.002, 0.0, 0.05),
        d=(0.5, 0.2, 0.0),
        r=(20.0, 15.0, 25.0),
        theta0=(0.2, 0.45, 0.8),
        theta_dot0=(0.01, -0.02, 0.0),
        gamma=((20.0, 10.0, 2.0), (10.0, 20.0, 10.0), (2.0, 10.0, 20.0)),
    ) | {"n_agents": n}


def inputs_at(t: float, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Prescribed smooth readings y_i(t), w±_i(t) (open loop: both solvers see the same F)."""
    i = np.arange(n)
    y = 0.02 + 0.01 * np.sin(0.7 * t + i)
    wm = 0.3 + 0.2 * np.cos(0.5 * t + 2 * i)
    wp = 0.3 + 0.2 * np.sin(0.9 * t - i)
    return y, wm, wp


def ramps(t: float, n: int, inputs=inputs_at):
    """The step's inputs at t and their slopes to t + H (a master's first-order hold)."""
    a, b = inputs(t, n), inputs(t + H, n)
    return a, tuple((q - p) / H for p, q in zip(a, b, strict=True))


class Reference:
    """One vehicle's hybrid dynamics by solve_ivp (DOP853, rtol 1e-12) with terminal events:
    free (split where f reaches ±f_max, then m θ'' = ±f_max), on a wall (stopped while f pushes
    outward), at ±v_max (held while f pushes on). Exits off a wall or off v_max by brentq."""

    def __init__(self, cfg: AgentsConfig, i: int) -> None:
        self.m, self.k, self.d = cfg.m[i], cfg.k[i], cfg.d[i]
        self.lo, self.hi = cfg.eps, cfg.l - cfg.eps
        self.vmax, self.fmax = cfg.v_max, cfg.f_max
        self.mode = "free"
        self.walls = 0

    def f_raw(self, field, s, th, v):
        return field(s) - self.k * th - self.d * v

    def step(self, field, th: float, v: float, h: float) -> tuple[float, float]:
        s = 0.0
        for _ in range(50):
            if s >= h:
                return th, v
            f = self.f_raw(field, s, th, v)
            if self.mode == "free" and abs(v) >= self.vmax and v * f >= 0.0:
                self.mode = "vmax+" if v > 0 else "vmax-"
            elif self.mode == "free" and abs(f) >= self.fmax:
                self.mode = "fsat+" if f > 0 else "fsat-"
            if self.mode == "wall":
                inward = 1.0 if th == self.lo else -1.0

                def g(x, inward=inward, th=th):
                    return inward * self.f_raw(field, x, th, 0.0)

                if g(s) > 0.0:
                    self.mode = "free"
                elif g(h) <= 0.0:
                    return th, 0.0
                else:
                    s, self.mode = brentq(g, s, h, xtol=1e-16, rtol=1e-15), "free"
            elif self.mode in ("vmax+", "vmax-"):
                vv = self.vmax if self.mode == "vmax+" else -self.vmax
                s0, th0 = s, th

                def g(x, vv=vv, s0=s0, th0=th0):
                    return math.copysign(1.0, vv) * self.f_raw(field, x, th0 + vv * (x - s0), vv)

                if g(s) < 0.0:
                    self.mode = "free"
                    continue
                end = h if g(h) >= 0.0 else brentq(g, s, h, xtol=1e-16, rtol=1e-15)
                wall = self.lo if vv < 0 else self.hi
                wall_t = s0 + (wall - th0) / vv
                if wall_t < end:
                    th, v, s, self.mode = wall, 0.0, wall_t, "wall"
                    self.walls += 1
                else:
                    th, v, s = th0 + vv * (end - s0), vv, end
                    if end < h:
                        self.mode = "free"
            else:
                th, v, s = self.free(field, th, v, s, h)
        raise AssertionError("the reference did not finish the step")

    def free(self, field, th, v, s, h):
        sat = self.mode in ("fsat+", "fsat-")
        sign = 1.0 if self.mode == "fsat+" else -1.0

        def rhs(x, q):
            f = self.f_raw(field, x, q[0], q[1])
            f = sign * self.fmax if sat else f
            return [q[1], f / self.m]

        def ev(fn, direction):
            fn.terminal, fn.direction = True, direction
            return fn

        events = [
            ev(lambda x, q: q[0] - self.lo, -1),
            ev(lambda x, q: q[0] - self.hi, 1),
        ]
        names = ["lo", "hi"]
        if math.isfinite(self.vmax):
            events += [ev(lambda x, q: q[1] - self.vmax, 1), ev(lambda x, q: q[1] + self.vmax, -1)]
            names += ["vmax+", "vmax-"]
        if math.isfinite(self.fmax):
            if sat:
                events.append(
                    ev(lambda x, q: sign * self.f_raw(field, x, q[0], q[1]) - self.fmax, -1)
                )
                names.append("unsat")
            else:
                events += [
                    ev(lambda x, q: self.f_raw(field, x, q[0], q[1]) - self.fmax, 1),
                    ev(lambda x, q: self.f_raw(field, x, q[0], q[1]) + self.fmax, -1),
                ]
                names += ["fsat+", "fsat-"]
        sol = solve_ivp(
            rhs, (s, h), [th, v], method="DOP853", rtol=1e-12, atol=1e-15, events=events
        )
        if sol.status != 1:
            return sol.y[0, -1], sol.y[1, -1], h
        hits = [(te[0], j) for j, te in enumerate(sol.t_events) if te.size]
        te, j = min(hits)
        q = sol.y_events[j][0]
        name = names[j]
        if name in ("lo", "hi"):
            self.walls += 1
            self.mode = "wall"
            return (self.lo if name == "lo" else self.hi), 0.0, te
        if name in ("vmax+", "vmax-"):
            self.mode = name
            return q[0], (self.vmax if name == "vmax+" else -self.vmax), te
        self.mode = "free" if name == "unsat" else name
        return q[0], q[1], te


def run_both(cfg: AgentsConfig, steps: int, inputs=inputs_at):
    """θ, θ' of the core and of the reference after each step, open loop."""
    n = cfg.n_agents
    core = AgentsCore(cfg)
    refs = [Reference(cfg, i) for i in range(n)]
    th, v = core.theta.copy(), core.theta_dot.copy()
    got, want = [], []
    for j in range(steps):
        (y, wm, wp), rates = ramps(j * H, n, inputs)
        theta0 = core.theta.copy()  # the neighbour sets of the step's start
        core.step(H, y, wm, wp, rates)

        def field(s, i, theta0=theta0, y=y, wm=wm, wp=wp, rates=rates):
            moved = [x + dx * s for x, dx in zip((y, wm, wp), rates, strict=True)]
            return field_force(cfg, theta0, *moved)[i]

        for i, ref in enumerate(refs):
            th[i], v[i] = ref.step(lambda s, i=i: field(s, i), th[i], v[i], H)
        got.append(np.concatenate((core.theta, core.theta_dot)))
        want.append(np.concatenate((th, v)))
    return np.array(got), np.array(want), refs


@pytest.mark.parametrize("law", MOBILE)
def test_each_law_with_ramped_inputs_matches_an_independent_solve(law):
    cfg = AgentsConfig(law=law, **three())
    got, want, _ = run_both(cfg, 300)
    err = float(np.max(np.abs(got - want)))
    moved = float(np.max(np.abs(want[-1, :3] - np.array(cfg.theta0))))
    print(f"{law}: max |core − solve_ivp| over 3 s = {err:.2e} (the agents moved {moved:.3f})")
    assert err < TOL
    assert moved > 1e-3


def wall_inputs(t: float, n: int):
    """y > 0 and w+ − w− = 0.4 cos(1.3 t): with p = 10 and Γ = 20 a field force
    F = −1.6 cos(1.3 t) pushes left until t ≈ 1.21 s, then right."""
    return np.full(n, 0.02), np.full(n, 0.3), np.full(n, 0.3 + 0.4 * math.cos(1.3 * t))


@pytest.mark.parametrize(
    ("theta0", "limits", "events"),
    [
        (0.3, {}, "wall"),
        (0.3, {"v_max": 0.3}, "v_max, then the wall"),
        (0.1, {"f_max": 0.12}, "f_max, then the wall"),
    ],
)
def test_wall_and_limits_as_events_match_an_independent_solve(theta0, limits, events):
    """The vehicle runs into the wall ε (at v_max, or with its force clipped), rests there and
    leaves inward when the force turns: θ, θ' to 1e-10 of the hybrid reference."""
    cfg = AgentsConfig(
        n_agents=1,
        law="theorem1",
        p=10.0,
        m=(1.0,),
        k=(0.002,),
        d=(0.5,),
        r=(20.0,),
        gamma=((20.0,),),
        theta0=(theta0,),
        theta_dot0=(0.0,),
        **limits,
    )
    got, want, refs = run_both(cfg, 200, wall_inputs)
    err = float(np.max(np.abs(got - want)))
    theta, speed = want[:, 0], np.abs(want[:, 1])
    rested = int(np.sum(theta == cfg.eps))
    print(
        f"{events}: max |core − solve_ivp| = {err:.2e}; {rested} steps on the wall, "
        f"θ(2) = {theta[-1]:.4f}, max |θ'| = {speed.max():.4f}"
    )
    assert refs[0].walls == 1 and rested > 5  # it rested on the wall …
    assert theta[-1] > cfg.eps + 0.01  # … and left it
    if "v_max" in limits:
        assert np.sum(speed == limits["v_max"]) > 5  # it cruised at the limit
    assert err < TOL


def test_many_agents_at_once_equal_each_alone():
    """The batched step (64 vehicles, different masses) equals 64 one-vehicle steps."""
    n = 64
    rng = np.random.default_rng(4)
    theta0 = tuple(np.linspace(0.1, 0.9, n))
    kw = dict(
        law="corollary1",
        m=tuple(rng.uniform(0.5, 2, n)),
        k=tuple(rng.uniform(0, 0.01, n)),
        d=tuple(rng.uniform(0.1, 1, n)),
        r=tuple(rng.uniform(5, 30, n)),
    )
    cfg = AgentsConfig(
        n_agents=n,
        theta0=theta0,
        theta_dot0=(0.0,) * n,
        gamma=tuple(map(tuple, 20 * np.eye(n))),
        **kw,
    )
    core = AgentsCore(cfg)
    alone = [
        AgentsCore(
            AgentsConfig(
                n_agents=1,
                theta0=(theta0[i],),
                theta_dot0=(0.0,),
                gamma=((20.0,),),
                **{key: (val[i],) if isinstance(val, tuple) else val for key, val in kw.items()},
            )
        )
        for i in range(n)
    ]
    for j in range(100):
        (y, wm, wp), rates = ramps(j * H, n)
        core.step(H, y, wm, wp, rates)
        for i, one in enumerate(alone):
            one.step(
                H, y[i : i + 1], wm[i : i + 1], wp[i : i + 1], tuple(r[i : i + 1] for r in rates)
            )
    single = np.array([one.theta[0] for one in alone])
    assert np.max(np.abs(core.theta - single)) < 1e-15
