"""The agents' state and stepper: m θ'' = f solved exactly, walls and limits as events.

Within a communication step the inputs (y, w±) are held, or ramped with the first derivatives
a master gives (fmi2SetRealInputDerivatives), so the field part of f is an exact polynomial
F(s) = F0 + F1·s + F2·s² (`laws.field_force_coefficients`) and every vehicle obeys the linear
constant-coefficient system z' = A z in z = (θ, θ', F, F', F''):

    θ'' = (F − k θ − d θ')/m,   F''' = 0.

Its solution over an interval δ is z(δ) = exp(Aδ)·z(0): one 5 × 5 matrix per vehicle, computed
once per δ (scaling and squaring of the Taylor series, batched over the vehicles) and cached.
All vehicles advance at once; no substeps are needed for accuracy.

The limits are events on that exact trajectory. Each interval of at most `dt_max` (or shorter
where ‖A‖·δ > 1) is checked at its end: a vehicle beyond a wall [ε, l − ε], faster than v_max
or with |F − kθ − dθ'| > f_max there is re-run from the interval's start on its Taylor series
(exact to rounding for ‖A‖·δ ≤ 1), the first crossing located by safeguarded Newton to
rounding, and continued exactly in the regime the event starts:

- wall: the vehicle stops on it, θ' = 0, and stays while f pushes it outward (F − kθ ≤ 0 at
  ε, ≥ 0 at l − ε); it leaves, inward, when f turns;
- speed limit: θ' = ±v_max while f would speed it up further; it leaves when f turns;
- force limit: f = ±f_max, m θ'' = ±f_max, while |F − kθ − dθ'| ≥ f_max.

A crossing that is undone within one checked interval goes unseen (the check interval is
`dt_max`, 0.01 s by default).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from fmus.agents.laws import (
    feedback_and_field,
    field_force_coefficients,
    total_force,
)
from fmus.common.errors import InputError, finite_inputs, finite_rows
from fmus.common.steps import step_count

if TYPE_CHECKING:
    from fmus.agents.config import AgentsConfig

# Regimes of one vehicle within a step.
FREE, WALL_LO, WALL_HI, VLIM_POS, VLIM_NEG, FSAT_POS, FSAT_NEG = range(7)

#: Taylor terms of the trajectory on an event interval (‖A‖·δ ≤ 1: the rest is < 1e-25).
_TERMS = 26
#: Events handled in one check interval before the rest of it is taken as it is.
_MAX_EVENTS = 64


class AgentsOutputs(NamedTuple):
    """θ, θ', u and f at the current time and inputs."""

    theta: np.ndarray
    theta_dot: np.ndarray
    u: np.ndarray
    f: np.ndarray


# -- the exact propagator --------------------------------------------------------------------------
def system_matrices(m: np.ndarray, k: np.ndarray, d: np.ndarray) -> np.ndarray:
    """A (n, 5, 5) of z' = A z, z = (θ, θ', F, F', F''), one per vehicle."""
    n = m.size
    a = np.zeros((n, 5, 5))
    a[:, 0, 1] = 1.0
    a[:, 1, 0] = -k / m
    a[:, 1, 1] = -d / m
    a[:, 1, 2] = 1.0 / m
    a[:, 2, 3] = 1.0
    a[:, 3, 4] = 1.0
    return a


def expm(a: np.ndarray) -> np.ndarray:
    """exp(a) of a stack of square matrices: Taylor series of degree 18 after scaling by 2^-s
    to ‖a‖∞ ≤ 1/4 (truncation < 1e-28 relative), then s squarings."""
    norm = float(np.max(np.sum(np.abs(a), axis=-1))) if a.size else 0.0
    s = max(0, math.ceil(math.log2(norm / 0.25))) if norm > 0.25 else 0
    x = a / 2.0**s
    eye = np.broadcast_to(np.eye(a.shape[-1]), a.shape)
    out = eye + x / 18.0
    for j in range(17, 0, -1):
        out = eye + (x @ out) / j
    for _ in range(s):
        out = out @ out
    return out


#: most entries one configuration's memo keeps (`AgentsConfig.derived`: a propagator per
#: interval length and an interval count per step size in use)
_MAX_DERIVED = 64


def _propagator(cfg: AgentsConfig, delta: float) -> np.ndarray:
    """exp(A δ) (n, 5, 5) for the vehicles of cfg, computed once per δ; read-only."""
    memo = cfg.derived
    e = memo.get(delta)
    if e is None:
        arrays = cfg.arrays
        e = expm(system_matrices(arrays.m, arrays.k, arrays.d) * delta)
        e.flags.writeable = False
        if len(memo) >= _MAX_DERIVED:
            memo.clear()
        memo[delta] = e
    return e  # type: ignore[return-value]


def _rate_bound(cfg: AgentsConfig) -> float:
    """max over vehicles of ‖B‖∞ for B = [[0, 1], [−k/m, −d/m]] [1/s]."""
    memo = cfg.derived
    rate = memo.get("rate")
    if rate is None:
        rate = memo["rate"] = fastest_vehicle(cfg)[0]
    return rate  # type: ignore[return-value]


def fastest_vehicle(cfg: AgentsConfig) -> tuple[float, int]:
    """(max(1, (k_i + d_i)/m_i), i) of the vehicle where it is largest [1/s]: the bound on
    ‖B‖∞, B = [[0, 1], [−k/m, −d/m]], that limits the check intervals (inf when it overflows)."""
    a = cfg.arrays
    with np.errstate(over="ignore"):
        rates = np.maximum(1.0, (a.k + a.d) / a.m)
    i = int(np.argmax(rates))
    return float(rates[i]), i


def interval_count(cfg: AgentsConfig, h: float) -> float:
    """How many check intervals `advance` splits a step h into: ⌈h/dt_max⌉, and more where a
    vehicle's rate keeps ‖A‖·δ ≤ 1 (inf when the count overflows); kept per step size."""
    memo = cfg.derived
    key = ("intervals", h)
    count = memo.get(key)
    if count is None:
        count = step_count(max(h / cfg.dt_max, h * _rate_bound(cfg)))
        if len(memo) >= _MAX_DERIVED:
            memo.clear()
        memo[key] = count
    return count  # type: ignore[return-value]


# -- events on the exact trajectory of one vehicle --------------------------------------------------
@dataclass(frozen=True)
class _Vehicle:
    """One vehicle's constants for the event path."""

    a: np.ndarray  # (5, 5) A
    m: float
    k: float
    d: float
    lo: float
    hi: float
    v_max: float
    f_max: float

    def f_raw(self, z: np.ndarray) -> float:
        """F − kθ − dθ' (the force before the f_max clip)."""
        return float(z[2] - self.k * z[0] - self.d * z[1])


def _series(veh: _Vehicle, z: np.ndarray, regime: int) -> np.ndarray:
    """Taylor coefficients C (P+1, 5) with z(s) = Σ C_n s^n in the given regime (exact: the
    free regime's series converges to rounding for ‖A‖·s ≤ 1; the others are polynomials)."""
    c = np.zeros((_TERMS + 1, 5))
    c[0] = z
    if regime == FREE:
        for n in range(1, _TERMS + 1):
            c[n] = (veh.a @ c[n - 1]) / n
        return c
    # The field polynomial F, F', F'' (a chain: F''' = 0).
    c[1, 2:4] = z[3], z[4]
    c[2, 2] = 0.5 * z[4]
    if regime in (VLIM_POS, VLIM_NEG):
        c[1, 0] = z[1]
    elif regime in (FSAT_POS, FSAT_NEG):
        acc = (veh.f_max if regime == FSAT_POS else -veh.f_max) / veh.m
        c[1, 0] = z[1]
        c[1, 1] = acc
        c[2, 0] = 0.5 * acc
    return c


def _horner(c: np.ndarray, s: float) -> np.ndarray:
    out = c[-1].copy()
    for row in c[-2::-1]:
        out *= s
        out += row
    return out


def _poly(coef: list[float], s: float) -> tuple[float, float]:
    """p(s), p'(s) of Σ coef_n s^n."""
    p, dp = 0.0, 0.0
    for cn in reversed(coef):
        dp = dp * s + p
        p = p * s + cn
    return p, dp


def _first_root(coef: list[float], length: float) -> float:
    """The root in [0, length] of a polynomial g with g(0) ≥ 0 > g(length): safeguarded
    Newton on the bracket, to rounding; returns the bracket's side where g ≥ 0."""
    a, b = 0.0, length
    ga, _ = _poly(coef, a)
    if ga <= 0.0:
        return 0.0
    gb, _ = _poly(coef, b)
    x = a + (b - a) * ga / (ga - gb)
    for _ in range(200):
        gx, dgx = _poly(coef, x)
        if gx >= 0.0:
            a = x
        else:
            b = x
        if b - a <= 4e-16 * length:
            break
        nxt = x - gx / dgx if dgx != 0.0 else 0.5 * (a + b)
        if not a < nxt < b:
            nxt = 0.5 * (a + b)
        if nxt == x:
            break
        x = nxt
    return a


def _events(veh: _Vehicle, regime: int) -> list[tuple[np.ndarray, float, str]]:
    """The event functions g = ℓ·z + c of a regime (violated when < 0), with their names."""
    e0 = np.array([1.0, 0.0, 0.0, 0.0, 0.0])
    e1 = np.array([0.0, 1.0, 0.0, 0.0, 0.0])
    ef = np.array([-veh.k, -veh.d, 1.0, 0.0, 0.0])  # F − kθ − dθ'
    out: list[tuple[np.ndarray, float, str]] = []
    if regime not in (WALL_LO, WALL_HI):
        out += [(e0, -veh.lo, "wall_lo"), (-e0, veh.hi, "wall_hi")]
    if regime in (FREE, FSAT_POS, FSAT_NEG) and math.isfinite(veh.v_max):
        out += [(-e1, veh.v_max, "vmax_pos"), (e1, veh.v_max, "vmax_neg")]
    if regime == FREE and math.isfinite(veh.f_max):
        out += [(-ef, veh.f_max, "fmax_pos"), (ef, veh.f_max, "fmax_neg")]
    exits = {
        FSAT_POS: (ef, -veh.f_max),
        FSAT_NEG: (-ef, -veh.f_max),
        VLIM_POS: (ef, 0.0),
        VLIM_NEG: (-ef, 0.0),
        WALL_LO: (-ef, 0.0),
        WALL_HI: (ef, 0.0),
    }
    if regime in exits:
        out.append((*exits[regime], "exit"))
    return out


def _at_wall(veh: _Vehicle, z: np.ndarray, wall: int) -> int:
    """Stop on the wall (θ on it, θ' = 0); stay there while f pushes outward."""
    z[0] = veh.lo if wall == WALL_LO else veh.hi
    z[1] = 0.0
    f = veh.f_raw(z)
    return wall if (f <= 0.0 if wall == WALL_LO else f >= 0.0) else FREE


def _enter(veh: _Vehicle, z: np.ndarray, event: str, regime: int) -> tuple[int, bool]:
    """The regime after `event` at state z (modified in place); and whether a wall was hit."""
    if event == "wall_lo":
        return _at_wall(veh, z, WALL_LO), True
    if event == "wall_hi":
        return _at_wall(veh, z, WALL_HI), True
    if event == "vmax_pos":
        z[1] = veh.v_max
        return VLIM_POS, False
    if event == "vmax_neg":
        z[1] = -veh.v_max
        return VLIM_NEG, False
    if event == "fmax_pos":
        return FSAT_POS, False
    if event == "fmax_neg":
        return FSAT_NEG, False
    return FREE, False  # an exit


def _interval(
    veh: _Vehicle, z: np.ndarray, regime: int, delta: float
) -> tuple[np.ndarray, int, bool]:
    """Advance one vehicle δ seconds from z in `regime`, event by event, exactly."""
    z = z.copy()
    s, hit = 0.0, False
    for _ in range(_MAX_EVENTS):
        rest = delta - s
        c = _series(veh, z, regime)
        end = _horner(c, rest)
        first, which = rest, None
        for ell, const, name in _events(veh, regime):
            coef = (c @ ell).tolist()
            coef[0] += const
            if _poly(coef, rest)[0] < 0.0:
                root = _first_root(coef, rest)
                if root < first or which is None:
                    first, which = root, name
        if which is None:
            return end, regime, hit
        z = _horner(c, first) if first > 0.0 else z
        s += first
        regime, wall = _enter(veh, z, which, regime)
        hit |= wall
    # A tangency that keeps firing: finish the interval in the regime reached, clipped as a
    # check at its end would.
    end = _horner(_series(veh, z, regime), delta - s)
    end[1] = min(max(end[1], -veh.v_max), veh.v_max)
    if end[0] < veh.lo or end[0] > veh.hi:
        hit = True
        regime = _at_wall(veh, end, WALL_LO if end[0] < veh.lo else WALL_HI)
    return end, regime, hit


# -- all vehicles ---------------------------------------------------------------------------------
def _strictly_inside(theta: np.ndarray, lo: float, hi: float) -> bool:
    """Every θ in the open interval (lo, hi) (False for a NaN)."""
    # The ufuncs' own reductions (NaN propagates), without ndarray.min's Python wrapper.
    return bool(lo < np.minimum.reduce(theta) and np.maximum.reduce(theta) < hi)


def _initial_regimes(cfg: AgentsConfig, z: np.ndarray, hit: np.ndarray) -> np.ndarray:
    """The regime of each vehicle at the start of a step, from its state and F(0) (z is
    modified where a state violates a limit: on or beyond a wall moving outward, or above
    v_max, as a check at the end of an interval would leave it)."""
    n = z.shape[0]
    regime = np.zeros(n, dtype=np.int64)
    lo, hi = cfg.eps, cfg.l - cfg.eps
    theta, v = z[:, 0], z[:, 1]
    limited = math.isfinite(cfg.v_max) or math.isfinite(cfg.f_max)
    if not limited and _strictly_inside(theta, lo, hi):
        return regime  # the common case: all free, strictly inside the walls
    arrays = cfg.arrays
    k, d = arrays.k, arrays.d
    out_lo = (theta < lo) | ((theta == lo) & (v < 0.0))
    out_hi = (theta > hi) | ((theta == hi) & (v > 0.0))
    if out_lo.any() or out_hi.any():
        hit |= out_lo | out_hi
        theta[out_lo], theta[out_hi] = lo, hi
        v[out_lo | out_hi] = 0.0
    if limited:
        np.clip(v, -cfg.v_max, cfg.v_max, out=v)
    f = z[:, 2] - k * theta - d * v
    on_lo = (theta == lo) & (v == 0.0) & (f <= 0.0)
    on_hi = (theta == hi) & (v == 0.0) & (f >= 0.0)
    regime[on_lo], regime[on_hi] = WALL_LO, WALL_HI
    if limited:
        rest = regime == FREE
        vpos = rest & (v >= cfg.v_max) & (f >= 0.0)
        vneg = rest & (v <= -cfg.v_max) & (f <= 0.0)
        regime[vpos], regime[vneg] = VLIM_POS, VLIM_NEG
        rest = regime == FREE
        regime[rest & (f >= cfg.f_max)] = FSAT_POS
        regime[rest & (f <= -cfg.f_max)] = FSAT_NEG
    return regime


def _regime_ends(
    cfg: AgentsConfig, z: np.ndarray, end: np.ndarray, regime: np.ndarray, delta: float
) -> None:
    """Overwrite θ, θ' of `end` (= exp(Aδ) z, right for FREE) for the vehicles in the other
    regimes: held on a wall, at ±v_max, or accelerating at ±f_max/m."""
    wall = (regime == WALL_LO) | (regime == WALL_HI)
    vlim = (regime == VLIM_POS) | (regime == VLIM_NEG)
    fsat = (regime == FSAT_POS) | (regime == FSAT_NEG)
    end[wall, 0], end[wall, 1] = z[wall, 0], 0.0
    end[vlim, 0] = z[vlim, 0] + z[vlim, 1] * delta
    end[vlim, 1] = z[vlim, 1]
    if fsat.any():
        acc = np.where(regime == FSAT_POS, cfg.f_max, -cfg.f_max) / cfg.arrays.m
        end[fsat, 0] = (z[:, 0] + z[:, 1] * delta + 0.5 * acc * delta**2)[fsat]
        end[fsat, 1] = (z[:, 1] + acc * delta)[fsat]


def _flagged(cfg: AgentsConfig, end: np.ndarray, regime: np.ndarray) -> np.ndarray:
    """Vehicles with an event within the interval, as seen at its end."""
    lo, hi = cfg.eps, cfg.l - cfg.eps
    theta = end[:, 0]
    wall = (regime == WALL_LO) | (regime == WALL_HI)
    bad = ((theta < lo) | (theta > hi)) & ~wall
    if not (math.isfinite(cfg.v_max) or math.isfinite(cfg.f_max) or wall.any()):
        return bad
    v = end[:, 1]
    arrays = cfg.arrays
    f = end[:, 2] - arrays.k * theta - arrays.d * v
    free, fsat = regime == FREE, (regime == FSAT_POS) | (regime == FSAT_NEG)
    bad |= (free | fsat) & (np.abs(v) > cfg.v_max)
    bad |= free & (np.abs(f) > cfg.f_max)
    bad |= (regime == FSAT_POS) & (f < cfg.f_max)
    bad |= (regime == FSAT_NEG) & (f > -cfg.f_max)
    bad |= (regime == VLIM_POS) & (f < 0.0)
    bad |= (regime == VLIM_NEG) & (f > 0.0)
    bad |= (regime == WALL_LO) & (f > 0.0)
    bad |= (regime == WALL_HI) & (f < 0.0)
    return bad


def _coefficients(field, n: int) -> np.ndarray | list[np.ndarray]:
    """F0, F1, F2 (each (n,)) from a held F (an array) or its polynomial coefficients."""
    coef = [field] if isinstance(field, np.ndarray) and field.ndim == 1 else list(field)
    if len(coef) == 3:
        return coef
    out = np.zeros((3, n))
    for j, c in enumerate(coef):
        out[j] = c
    return out


def advance(
    cfg: AgentsConfig,
    theta: np.ndarray,
    theta_dot: np.ndarray,
    field: np.ndarray | tuple[np.ndarray, ...],
    h: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(θ, θ', wall_hit) after h seconds of m θ'' = f(F(s), θ, θ') with walls and limits.

    `field` is the field force F, held (an array), or its polynomial coefficients in the time
    s ∈ [0, h] into the step, (F0, F1[, F2]) with F(s) = F0 + F1·s + F2·s².
    """
    n = theta.size
    hit = np.zeros(n, dtype=bool)
    if not cfg.guidance.moves:
        return theta.copy(), np.zeros_like(theta_dot), hit
    coef = _coefficients(field, n)
    count = interval_count(cfg, h)
    if not math.isfinite(count):
        raise InputError(
            "communicationStepSize", f"= {h:g} s needs more check intervals than can be counted"
        )
    n_sub = int(count)
    delta = h / n_sub
    prop = _propagator(cfg, delta)
    # z = (θ, θ', F, F', F'') per vehicle, with F'' = 2·F2.
    z = np.concatenate((theta, theta_dot, coef[0], coef[1], 2.0 * coef[2])).reshape(5, n).T
    limited = math.isfinite(cfg.v_max) or math.isfinite(cfg.f_max)
    lo, hi = cfg.eps, cfg.l - cfg.eps
    # The common case, without limits and strictly inside the walls, needs no regimes.
    free = not limited and _strictly_inside(theta, lo, hi)
    regime = None if free else _initial_regimes(cfg, z, hit)
    vehicles: dict[int, _Vehicle] = {}
    for _ in range(n_sub):
        end = np.matmul(prop, z[:, :, None])[:, :, 0]
        if free:
            if _strictly_inside(end[:, 0], lo, hi):
                z = end  # every vehicle free and strictly inside the walls
                continue
            free, regime = False, np.zeros(n, dtype=np.int64)
        assert regime is not None
        if regime.any():
            _regime_ends(cfg, z, end, regime, delta)
        elif not limited and _strictly_inside(end[:, 0], lo, hi):
            z = end
            continue
        bad = _flagged(cfg, end, regime)
        for i in np.flatnonzero(bad).tolist():
            veh = vehicles.get(i) or vehicles.setdefault(i, _vehicle(cfg, i))
            end[i], regime[i], wall = _interval(veh, z[i], int(regime[i]), delta)
            hit[i] |= wall
        z = end
    return z[:, 0].copy(), z[:, 1].copy(), hit


def _vehicle(cfg: AgentsConfig, i: int) -> _Vehicle:
    m, k, d = float(cfg.m[i]), float(cfg.k[i]), float(cfg.d[i])
    return _Vehicle(
        a=system_matrices(np.array([m]), np.array([k]), np.array([d]))[0],
        m=m,
        k=k,
        d=d,
        lo=cfg.eps,
        hi=cfg.l - cfg.eps,
        v_max=cfg.v_max,
        f_max=cfg.f_max,
    )


def _frozen(*arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    """The arrays, made read-only (fresh ones: nothing else refers to them)."""
    for a in arrays:
        a.flags.writeable = False
    return arrays


class AgentsCore:
    """State (θ, θ') of the n vehicles and the feedback they apply."""

    def __init__(self, cfg: AgentsConfig) -> None:
        self.cfg = cfg
        #: θ, θ' (read-only: each step makes new ones, so outputs can hand them out uncopied)
        self.theta, self.theta_dot = _frozen(
            np.array(cfg.theta0, dtype=float),
            np.array(cfg.theta_dot0, dtype=float) if cfg.guidance.moves else np.zeros(cfg.n_agents),
        )
        self._wall_reported: set[int] = set()

    def outputs(
        self, y: np.ndarray, w_minus: np.ndarray, w_plus: np.ndarray, *, checked: bool = False
    ) -> AgentsOutputs:
        """θ, θ', u = −Γy over N_i and f, from the current state and the given inputs
        (`checked`: the caller has made sure they are finite float arrays of shape (n,))."""
        if not checked:
            y, w_minus, w_plus = self._inputs(y, w_minus, w_plus)
        u, field = feedback_and_field(self.cfg, self.theta, y, w_minus, w_plus)
        return AgentsOutputs(
            theta=self.theta,
            theta_dot=self.theta_dot,
            u=u,
            f=total_force(self.cfg, field, self.theta, self.theta_dot),
        )

    def step(
        self,
        h: float,
        y: np.ndarray,
        w_minus: np.ndarray,
        w_plus: np.ndarray,
        rates: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
        *,
        checked: bool = False,
    ) -> list[str]:
        """Advance h seconds with the inputs held, or ramped at `rates` = (ẏ, ẇ−, ẇ+).

        The neighbour sets are those of the step's start. Returns the warnings to log once.
        `checked`: the caller has made sure the inputs and rates are finite float arrays of
        shape (n,).
        """
        if not (math.isfinite(h) and h > 0.0):
            raise InputError("communicationStepSize", f"= {h} must be finite and > 0")
        if rates is None:
            if not checked:
                y, w_minus, w_plus = self._inputs(y, w_minus, w_plus)
            dy = dwm = dwp = np.zeros_like(y)
        elif checked:
            dy, dwm, dwp = rates
        else:
            y, w_minus, w_plus, dy, dwm, dwp = self._inputs(y, w_minus, w_plus, *rates)
        cfg = self.cfg
        if not cfg.guidance.moves:
            self.theta_dot = _frozen(np.zeros(cfg.n_agents))[0]
            return []
        coef = field_force_coefficients(cfg, self.theta, y, w_minus, w_plus, dy, dwm, dwp)
        theta, theta_dot, hit = advance(cfg, self.theta, self.theta_dot, coef, h)
        self.theta, self.theta_dot = _frozen(theta, theta_dot)
        warnings = []
        if np.count_nonzero(hit):
            for i in np.flatnonzero(hit).tolist():
                if i not in self._wall_reported:
                    self._wall_reported.add(i)
                    wall = cfg.eps if theta[i] <= 0.5 * cfg.l else cfg.l - cfg.eps
                    warnings.append(
                        f"agent {i + 1} reached the wall θ = {wall:g} (the limit [ε, l − ε]) "
                        "and stopped there; it can leave it only inward (reported once)"
                    )
        return warnings

    def snapshot(self) -> dict[str, np.ndarray]:
        """A copy of the whole state."""
        return {
            "theta": self.theta.copy(),
            "theta_dot": self.theta_dot.copy(),
            "wall_reported": np.array(sorted(self._wall_reported), dtype=np.int64),
        }

    def restore(self, snap: dict[str, np.ndarray]) -> None:
        """Return to a state made by `snapshot`; InputError("state", …) for anything it cannot
        have made (the arrays may come from the host's bytes), and nothing changes then."""
        n = self.cfg.n_agents
        for key in ("theta", "theta_dot", "wall_reported"):
            if key not in snap:
                raise InputError("state", f"holds no {key} of the agents")
        theta, theta_dot = np.asarray(snap["theta"]), np.asarray(snap["theta_dot"])
        reported = np.asarray(snap["wall_reported"])
        for key, a in (("theta", theta), ("theta_dot", theta_dot)):
            if a.dtype.kind != "f" or a.shape != (n,) or not np.isfinite(a).all():
                raise InputError(
                    "state",
                    f"holds {key} of {a.dtype} and shape {a.shape}, not {n} finite numbers",
                )
        if (
            reported.dtype.kind not in "iu"
            or reported.ndim != 1
            or not ((reported >= 0) & (reported < n)).all()
        ):
            raise InputError("state", f"holds agent numbers that are not in 0..{n - 1}")
        self.theta, self.theta_dot = _frozen(theta.astype(float), theta_dot.astype(float))
        self._wall_reported = {int(i) for i in reported}

    def _inputs(self, *arrays: np.ndarray) -> tuple[np.ndarray, ...]:
        """(y, w−, w+[, ẏ, ẇ−, ẇ+]) as float arrays of shape (n,); InputError names the first
        input that is not finite (or has the wrong shape). They are read, never kept."""
        n = self.cfg.n_agents
        # The usual case, float arrays of shape (n,) (the model's own views), is used as it
        # is, after one check of them all.
        if finite_rows(arrays, n) is not None:
            return arrays
        # The slow path converts them, and names the offending input.
        keys = ("y", "w_minus", "w_plus", "dy/dt", "dw_minus/dt", "dw_plus/dt")
        return tuple(finite_inputs(k, a, n) for k, a in zip(keys, arrays, strict=False))
