"""Guidance and feedback laws as plain functions of (state, inputs, params).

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

import numpy as np

from fmus.agents.config import MOBILE_LAWS, NON_INTERACTING_LAWS, AgentsConfig


def neighbour_mask(theta: np.ndarray, radius: float) -> np.ndarray:
    """N[i, j] = |θi − θj| < R; every agent is its own neighbour."""
    mask = np.abs(theta[:, None] - theta[None, :]) < radius
    np.fill_diagonal(mask, True)
    return mask


def network_sum(cfg: AgentsConfig, theta: np.ndarray, y: np.ndarray) -> np.ndarray:
    """s_i = Σ_{j∈N_i} r_ij y_j (the networked readings; r_i y_i for the non-interacting laws)."""
    if cfg.law in NON_INTERACTING_LAWS:
        return np.asarray(cfg.r) * y
    return (cfg.gamma_matrix * neighbour_mask(theta, cfg.R)) @ y


def feedback(cfg: AgentsConfig, theta: np.ndarray, y: np.ndarray) -> np.ndarray:
    """u = −s, or 0 for the law `off`."""
    if cfg.law == "off":
        return np.zeros_like(y)
    return -network_sum(cfg, theta, y)


def field_force(
    cfg: AgentsConfig, theta: np.ndarray, y: np.ndarray, w_minus: np.ndarray, w_plus: np.ndarray
) -> np.ndarray:
    """The part of f that the measured field drives (constant while the inputs are held)."""
    if cfg.law not in MOBILE_LAWS:
        return np.zeros_like(y)
    if cfg.law == "theorem1":
        return -cfg.p * (w_plus - w_minus) * network_sum(cfg, theta, y)
    if cfg.law == "theorem1_as_printed":
        return -cfg.p * (w_minus - w_plus) * network_sum(cfg, theta, y)
    r = np.asarray(cfg.r)
    if cfg.law == "corollary1":
        return -cfg.p * r * cfg.eps * (w_plus**2 - w_minus**2)
    return -cfg.p * r * cfg.eps * (w_minus**2 - w_plus**2)


def total_force(
    cfg: AgentsConfig, field: np.ndarray, theta: np.ndarray, theta_dot: np.ndarray
) -> np.ndarray:
    """f = field − k θ − d θ', clipped to ±f_max; zero for the laws that hold θ0."""
    if cfg.law not in MOBILE_LAWS:
        return np.zeros_like(theta)
    f = field - np.asarray(cfg.k) * theta - np.asarray(cfg.d) * theta_dot
    return np.clip(f, -cfg.f_max, cfg.f_max)
