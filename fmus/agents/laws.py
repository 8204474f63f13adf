"""Guidance and feedback laws as plain functions of (state, inputs, params), chosen once by name
from `LAWS`.

With w± = w(θ ± ε) and N_i = {j : |θi − θj| < R}:

    u_i = −Σ_{j∈N_i} r_ij y_j                                  (theorem1*, fixed)
    u_i = −r_i y_i                                             (corollary1*)
    theorem1:              f_i = −p (w+ − w−) Σ_{j∈N_i} r_ij y_j − k_i θ_i − d_i θ_i'
    theorem1_as_printed:   f_i = −p (w− − w+) Σ_{j∈N_i} r_ij y_j − k_i θ_i − d_i θ_i'
    corollary1:            f_i = −p r_i ε (w+² − w−²) − k_i θ_i − d_i θ_i'
    corollary1_as_printed: f_i = −p r_i ε (w−² − w+²) − k_i θ_i − d_i θ_i'
    fixed, off:            f_i = 0 and θ_i stays; off also has u = 0.

theorem1 is the sign the Lyapunov proof needs: d/dθ ∫_{θ−ε}^{θ+ε} w dx = w+ − w−, so
dV2/dt has the cross term 2p Σ (Γy)_i (w+ − w−) θ_i', which this f_i cancels in dV4/dt.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from fmus.agents.config import AgentsConfig


@dataclass(frozen=True)
class ConfigArrays:
    """A configuration's per-agent tuples as read-only float arrays (built once per config)."""

    gamma: np.ndarray
    m: np.ndarray
    k: np.ndarray
    d: np.ndarray
    r: np.ndarray

    @classmethod
    def of(cls, cfg: AgentsConfig) -> ConfigArrays:
        """Γ, m, k, d, r of cfg (AgentsConfig.arrays keeps them: converting the tuples on every
        call would cost O(n²))."""
        arrays = {}
        for name in ("gamma", "m", "k", "d", "r"):
            a = np.array(getattr(cfg, name), dtype=float)
            a.flags.writeable = False
            arrays[name] = a
        return cls(**arrays)


def neighbour_mask(theta: np.ndarray, radius: float) -> np.ndarray:
    """N[i, j] = |θi − θj| < R; every agent is its own neighbour."""
    mask = np.abs(theta[:, None] - theta[None, :]) < radius
    np.fill_diagonal(mask, True)
    return mask


Coefficients = tuple[np.ndarray, np.ndarray, np.ndarray]
#: (w−, w+) at the agents
Pair = tuple[np.ndarray, np.ndarray]
#: (ẏ, ẇ−, ẇ+)
Rates = tuple[np.ndarray, np.ndarray, np.ndarray]
#: (cfg, θ, y, (w−, w+), (ẏ, ẇ−, ẇ+) or None[, readings]) → (F0, F1, F2); rates None: F0 alone
#: is wanted; readings: network_sum(cfg, θ, y) when the caller has it.
FieldLaw = Callable[..., Coefficients]


@dataclass(frozen=True)
class Law:
    """One guidance law: whether the vehicles move, how the feedback is formed, and the field
    part of the force (None: no force, the vehicles hold θ0)."""

    #: u_i = −Σ_{j∈N_i} r_ij y_j over the network, else the non-interacting u_i = −r_i y_i
    networked: bool
    #: the actuators act (False for `off`: u = 0)
    actuates: bool
    field: FieldLaw | None

    @property
    def moves(self) -> bool:
        """The vehicles move (a field force drives them)."""
        return self.field is not None


def network_sum(cfg: AgentsConfig, theta: np.ndarray, y: np.ndarray) -> np.ndarray:
    """s_i = Σ_{j∈N_i} r_ij y_j (the networked readings; r_i y_i for the non-interacting laws)."""
    arrays = cfg.arrays
    if not cfg.guidance.networked:
        return arrays.r * y
    # ndarray.dot, not @: the same product at half the call cost on these small matrices.
    if math.isinf(cfg.R):  # everyone hears everyone: the mask is all ones
        return arrays.gamma.dot(y)
    return (arrays.gamma * neighbour_mask(theta, cfg.R)).dot(y)


def _networked(sign: float) -> FieldLaw:
    """theorem1 (sign +1): F = −p (w+ − w−) s; as printed (−1): F = −p (w− − w+) s, with s the
    networked readings; both factors are linear in s, so F is quadratic."""

    def field(
        cfg: AgentsConfig,
        theta: np.ndarray,
        y: np.ndarray,
        w: Pair,
        rates: Rates | None = None,
        readings: np.ndarray | None = None,
    ) -> Any:
        # −p·sign is exact (sign = ±1), so c·(w+ − w−) is −p·(sign·(w+ − w−)) to the bit.
        cg = (-cfg.p * sign) * (w[1] - w[0])
        s0 = network_sum(cfg, theta, y) if readings is None else readings
        if rates is None:
            return cg * s0, None, None
        y_rate, wm_rate, wp_rate = rates
        cdg = (-cfg.p * sign) * (wp_rate - wm_rate)
        s1 = network_sum(cfg, theta, y_rate)
        return cg * s0, cg * s1 + cdg * s0, cdg * s1

    return field


def _corollary(sign: float) -> FieldLaw:
    """corollary1 (sign +1): F = −p r ε (w+² − w−²); as printed (−1): (w−² − w+²)."""

    def field(
        cfg: AgentsConfig,
        theta: np.ndarray,
        y: np.ndarray,
        w: Pair,
        rates: Rates | None = None,
        readings: np.ndarray | None = None,
    ) -> Any:
        c = -sign * cfg.p * cfg.arrays.r * cfg.eps
        a, b = w[1], w[0]
        if rates is None:
            return c * (a**2 - b**2), None, None
        _, db, da = rates
        # c·(a² − b²) with a, b linear in s.
        return c * (a**2 - b**2), c * (2.0 * (a * da - b * db)), c * (da**2 - db**2)

    return field


#: The guidance laws by name: the parameter `law` picks one, once (AgentsConfig.guidance).
LAWS: dict[str, Law] = {
    "theorem1": Law(networked=True, actuates=True, field=_networked(+1.0)),
    "theorem1_as_printed": Law(networked=True, actuates=True, field=_networked(-1.0)),
    "corollary1": Law(networked=False, actuates=True, field=_corollary(+1.0)),
    "corollary1_as_printed": Law(networked=False, actuates=True, field=_corollary(-1.0)),
    "fixed": Law(networked=True, actuates=True, field=None),
    "off": Law(networked=True, actuates=False, field=None),
}


def feedback(cfg: AgentsConfig, theta: np.ndarray, y: np.ndarray) -> np.ndarray:
    """u = −s, or 0 for the law `off`."""
    if not cfg.guidance.actuates:
        return np.zeros_like(y)
    return -network_sum(cfg, theta, y)


def feedback_and_field(
    cfg: AgentsConfig, theta: np.ndarray, y: np.ndarray, w_minus: np.ndarray, w_plus: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(`feedback`, `field_force`) with the network readings formed once (bit for bit the
    same)."""
    law = cfg.guidance
    if not law.actuates:
        return np.zeros_like(y), field_force(cfg, theta, y, w_minus, w_plus)
    readings = network_sum(cfg, theta, y)
    if law.field is None:
        return -readings, np.zeros_like(y)
    return -readings, law.field(cfg, theta, y, (w_minus, w_plus), None, readings)[0]


def field_force(
    cfg: AgentsConfig, theta: np.ndarray, y: np.ndarray, w_minus: np.ndarray, w_plus: np.ndarray
) -> np.ndarray:
    """The part of f that the measured field drives (constant while the inputs are held)."""
    law = cfg.guidance.field
    if law is None:
        return np.zeros_like(y)
    return law(cfg, theta, y, (w_minus, w_plus))[0]


def field_force_coefficients(
    cfg: AgentsConfig,
    theta: np.ndarray,
    y: np.ndarray,
    w_minus: np.ndarray,
    w_plus: np.ndarray,
    y_rate: np.ndarray,
    w_minus_rate: np.ndarray,
    w_plus_rate: np.ndarray,
) -> Coefficients:
    """(F0, F1, F2) with F0 + F1·s + F2·s² = field_force(θ, y + ẏs, w− + ẇ−s, w+ + ẇ+s).

    With inputs ramped linearly the field part of f is exactly quadratic in s: the networked
    laws multiply two linear factors, the corollary laws square the edge samples. F0 is
    field_force at s = 0, bit for bit. The neighbour sets are those of θ.
    """
    law = cfg.guidance.field
    if law is None:
        zero = np.zeros_like(y)
        return zero, zero, zero
    return law(cfg, theta, y, (w_minus, w_plus), (y_rate, w_minus_rate, w_plus_rate))


def total_force(
    cfg: AgentsConfig, field: np.ndarray, theta: np.ndarray, theta_dot: np.ndarray
) -> np.ndarray:
    """f = field − k θ − d θ', clipped to ±f_max; zero for the laws that hold θ0."""
    if not cfg.guidance.moves:
        return np.zeros_like(theta)
    arrays = cfg.arrays
    f = field - arrays.k * theta - arrays.d * theta_dot
    if math.isinf(cfg.f_max):
        return f
    return np.minimum(np.maximum(f, -cfg.f_max), cfg.f_max)
