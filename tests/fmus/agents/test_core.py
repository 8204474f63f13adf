"""The agents' numerics: laws and their signs, the network, walls, limits and dynamics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fmus.agents.config import LAWS, AgentsConfig
from fmus.agents.core import AgentsCore, advance
from fmus.agents.laws import feedback, field_force, neighbour_mask
from fmus.common.errors import ConfigError, InputError

EPS = 0.035


def one(**kw) -> AgentsConfig:
    """A single agent at 0.5 (per-agent tuples of length 1), with `kw` overriding."""
    base = dict(
        n_agents=1,
        theta0=(0.5,),
        theta_dot0=(0.0,),
        m=(1.0,),
        k=(0.0,),
        d=(0.5,),
        gamma=((20.0,),),
        r=(20.0,),
    )
    base.update(kw)
    return AgentsConfig(**base)


def sample(field, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """y (box integral by Simpson's rule), w(θ−ε), w(θ+ε) of a frozen field w(x)."""
    y = np.array(
        [np.trapezoid(field(xs), xs) for xs in (np.linspace(t - EPS, t + EPS, 2001) for t in theta)]
    )
    return y, field(theta - EPS), field(theta + EPS)


def run(cfg: AgentsConfig, field, t_end: float, h: float = 0.01) -> np.ndarray:
    """θ(t) at the communication points of a closed loop with a frozen field."""
    core = AgentsCore(cfg)
    out = [core.theta.copy()]
    for _ in range(round(t_end / h)):
        core.step(h, *sample(field, core.theta))
        out.append(core.theta.copy())
    return np.array(out)


def test_stationary_in_a_field_symmetric_about_the_agent():
    field = lambda x: np.exp(-((x - 0.4) ** 2) / 0.01)  # noqa: E731
    for law in ("theorem1", "theorem1_as_printed", "corollary1", "corollary1_as_printed"):
        traj = run(one(law=law, theta0=(0.4,)), field, 5.0)
        assert np.max(np.abs(traj - 0.4)) < 1e-12, law


@pytest.mark.parametrize("law", ["theorem1", "theorem1_as_printed", "corollary1"])
def test_mirror_symmetry(law):
    field = lambda x: np.sin(np.pi * x) * np.exp(-3 * x) + 0.3 * x  # noqa: E731
    mirrored = lambda x: field(1.0 - x)  # noqa: E731
    a = run(AgentsConfig(law=law, theta0=(0.2, 0.7)), field, 8.0)
    b = run(AgentsConfig(law=law, theta0=(0.8, 0.3)), mirrored, 8.0)
    assert np.ptp(a[:, 0]) > 1e-3 and np.ptp(a[:, 1]) > 1e-3  # the agents do move
    # Mirroring x → l − x maps θ to l − θ; the k θ spring (towards 0) is not mirror-symmetric,
    # so it is switched off here.
    a = run(AgentsConfig(law=law, theta0=(0.2, 0.7), k=(0, 0)), field, 8.0)
    b = run(AgentsConfig(law=law, theta0=(0.8, 0.3), k=(0, 0)), mirrored, 8.0)
    assert np.max(np.abs(a - (1.0 - b))) < 1e-12


def test_sign_theorem1_and_as_printed_push_opposite_ways():
    """w rises to the right and y > 0: theorem1 gives f = −p(w+ − w−)Γy < 0, as printed > 0."""
    rising = lambda x: 0.5 + x  # noqa: E731
    y, wm, wp = sample(rising, np.array([0.5]))
    assert y[0] > 0 and wp[0] > wm[0]
    signs = {}
    for law in ("theorem1", "theorem1_as_printed", "corollary1", "corollary1_as_printed"):
        cfg = one(law=law)
        f = field_force(cfg, np.array([0.5]), y, wm, wp)[0]
        traj = run(cfg, rising, 1.0)
        assert np.sign(traj[-1, 0] - 0.5) == np.sign(f) != 0
        signs[law] = np.sign(f)
    assert signs["theorem1"] == -1 and signs["theorem1_as_printed"] == +1
    assert signs["corollary1"] == -1 and signs["corollary1_as_printed"] == +1
    # The formula, term by term: −p (w+ − w−) Γ y for theorem1.
    cfg = one(law="theorem1")
    assert field_force(cfg, np.array([0.5]), y, wm, wp)[0] == pytest.approx(
        -1.0 * (wp[0] - wm[0]) * 20.0 * y[0], rel=1e-15
    )


def test_network_uses_only_neighbours_within_radius():
    theta = np.array([0.1, 0.2, 0.8])
    y = np.array([1.0, 2.0, 4.0])
    g = ((20.0, 10.0, 5.0), (10.0, 20.0, 10.0), (5.0, 10.0, 20.0))
    near = AgentsConfig(n_agents=3, gamma=g, R=0.3, **per_agent(3))
    assert neighbour_mask(theta, 0.3).tolist() == [
        [True, True, False],
        [True, True, False],
        [False, False, True],
    ]
    assert feedback(near, theta, y).tolist() == [-(20 + 20), -(10 + 40), -(80)]
    full = AgentsConfig(n_agents=3, gamma=g, **per_agent(3))
    assert np.array_equal(feedback(full, theta, y), -np.asarray(g) @ y)
    # The non-interacting law never uses another agent's reading.
    cor = AgentsConfig(
        n_agents=3, gamma=g, law="corollary1", r=(1.0, 2.0, 3.0), **per_agent(3, r=False)
    )
    assert feedback(cor, theta, y).tolist() == [-1.0, -4.0, -12.0]


def per_agent(n: int, r: bool = True) -> dict:
    out = dict(
        m=(1.0,) * n,
        k=(0.002,) * n,
        d=(0.5,) * n,
        theta0=(0.1, 0.2, 0.8)[:n],
        theta_dot0=(0.0,) * n,
    )
    if r:
        out["r"] = (20.0,) * n
    return out


def test_wall_stops_the_agent_at_eps():
    cfg = one(theta0=(0.2,), theta_dot0=(-1.0,), d=(0.0,))
    core = AgentsCore(cfg)
    warnings = []
    for _ in range(100):
        warnings += core.step(0.01, np.zeros(1), np.zeros(1), np.zeros(1))
        assert core.theta[0] >= EPS
    assert core.theta[0] == EPS and core.theta_dot[0] == 0.0
    assert len(warnings) == 1 and "wall" in warnings[0]


def test_damping_only_matches_the_closed_form():
    """p = 0, k = 0: θ' = v0 e^{−(d/m)t}, θ = θ0 + v0 (m/d)(1 − e^{−(d/m)t}).

    p only scales the field term, which `advance` takes as its `field` argument: p = 0 is that
    argument at zero (the config itself refuses p ≤ 0, as the paper requires p > 0).
    """
    cfg = one(theta0=(0.3,), theta_dot0=(0.2,), m=(2.0,), d=(0.7,))
    theta, v = np.array([0.3]), np.array([0.2])
    field = np.zeros(1)
    for _ in range(50):
        theta, v, _ = advance(cfg, theta, v, field, 0.1)
    t = 50 * 0.1
    decay = math.exp(-0.7 / 2.0 * t)
    assert v[0] == pytest.approx(0.2 * decay, rel=1e-10)
    assert theta[0] == pytest.approx(0.3 + 0.2 * 2.0 / 0.7 * (1 - decay), rel=1e-10)


def test_speed_and_force_limits():
    cfg = one(d=(0.0,), v_max=0.05, f_max=0.1)
    theta, v, _ = advance(cfg, np.array([0.5]), np.zeros(1), np.array([5.0]), 0.2)
    assert v[0] == pytest.approx(0.02)  # f clipped to 0.1 over 0.2 s, m = 1
    theta, v, _ = advance(cfg, theta, v, np.array([5.0]), 2.0)
    assert v[0] == 0.05


def test_fixed_and_off_hold_position():
    rising = lambda x: 0.5 + x  # noqa: E731
    for law in ("fixed", "off"):
        cfg = AgentsConfig(law=law, theta_dot0=(0.3, -0.3))
        traj = run(cfg, rising, 1.0)
        assert np.all(traj == np.array([0.2, 0.8]))
    core = AgentsCore(AgentsConfig(law="off"))
    assert np.all(core.outputs(np.ones(2), np.zeros(2), np.ones(2)).u == 0.0)
    core = AgentsCore(AgentsConfig(law="fixed"))
    assert core.outputs(np.ones(2), np.zeros(2), np.ones(2)).u.tolist() == [-30.0, -30.0]


@pytest.mark.parametrize(
    ("kwargs", "key", "phrase"),
    [
        ({"gamma": ((20.0, 10.0), (5.0, 20.0))}, "Gamma[1,2]", "symmetric"),
        ({"gamma": ((1.0, 2.0), (2.0, 1.0))}, "Gamma", "smallest eigenvalue is -1"),
        ({"m": (1.0, 0.0)}, "m[2]", "> 0"),
        ({"m": (-1.0, 1.0)}, "m[1]", "> 0"),
        ({"p": 0.0}, "p", "> 0"),
        ({"p": -1.0}, "p", "> 0"),
        ({"theta0": (0.01, 0.8)}, "theta0[1]", "outside [ε, l − ε] = [0.035, 0.965]"),
        ({"theta0": (0.2, 0.99)}, "theta0[2]", "outside"),
        ({"law": "theorem2"}, "law", "'theorem1', 'theorem1_as_printed'"),
        ({"R": 0.0}, "R", "> 0"),
        ({"k": (math.nan, 0.0)}, "k[1]", "not finite"),
        ({"d": (0.5,)}, "d", "expected n = 2"),
    ],
)
def test_bad_parameters_are_named(kwargs, key, phrase):
    with pytest.raises(ConfigError) as err:
        AgentsConfig(**kwargs)
    assert err.value.key == key
    assert phrase in str(err.value)


def test_every_law_is_listed_in_the_refusal():
    with pytest.raises(ConfigError) as err:
        AgentsConfig(law="nope")
    for law in LAWS:
        assert repr(law) in str(err.value)


def test_nan_input_is_refused():
    core = AgentsCore(AgentsConfig())
    with pytest.raises(InputError) as err:
        core.step(0.01, np.array([0.0, math.nan]), np.zeros(2), np.zeros(2))
    assert err.value.key == "y[2]" and "not finite" in str(err.value)
    assert core.theta.tolist() == [0.2, 0.8]


def test_inputs_the_caller_checked_give_the_same_numbers():
    """checked=True (the model has checked its input block) only skips the check."""
    y, wm, wp = np.array([0.04, 0.01]), np.array([0.6, 0.02]), np.array([0.5, 0.01])
    rates = (np.array([-0.01, 0.002]), np.array([-0.1, 0.0]), np.array([0.05, 0.01]))
    a, b = AgentsCore(AgentsConfig()), AgentsCore(AgentsConfig())
    for _ in range(3):
        a.step(0.01, y, wm, wp, rates)
        b.step(0.01, y, wm, wp, rates, checked=True)
        assert np.array_equal(a.theta, b.theta) and np.array_equal(a.theta_dot, b.theta_dot)
        a.step(0.01, y, wm, wp)
        b.step(0.01, y, wm, wp, checked=True)
        got, want = b.outputs(y, wm, wp, checked=True), a.outputs(y, wm, wp)
        assert all(np.array_equal(g, w) for g, w in zip(got, want, strict=True))


def test_ramped_inputs_match_fine_held_steps():
    """step(h, …, rates) with y(s) = y + ẏ s equals the limit of short held steps."""
    cfg = AgentsConfig()
    y, wm, wp = np.array([0.04, 0.01]), np.array([0.6, 0.02]), np.array([0.5, 0.01])
    dy, dwm, dwp = np.array([-0.01, 0.002]), np.array([-0.1, 0.0]), np.array([0.05, 0.01])
    ramp = AgentsCore(cfg)
    ramp.step(0.5, y, wm, wp, (dy, dwm, dwp))
    fine = AgentsCore(cfg)
    n = 2000
    for j in range(n):
        s = (j + 0.5) * 0.5 / n
        fine.step(0.5 / n, y + dy * s, wm + dwm * s, wp + dwp * s)
    held = AgentsCore(cfg)
    held.step(0.5, y, wm, wp)
    assert np.max(np.abs(ramp.theta - fine.theta)) < 1e-9
    assert np.max(np.abs(ramp.theta - held.theta)) > 1e-5
