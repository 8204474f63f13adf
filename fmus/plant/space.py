"""P1 finite elements on a uniform grid with Dirichlet ends, and the exact box integrals.

Unknowns are the interior nodal values w_j = w(x_j), x_j = j·dx, j = 1..N−1. The box
b(x;θ) = 1 on [θ−ε, θ+ε] is integrated exactly against each hat function, so the load
g_j(θ) = ∫ b φ_j dx and the reading y = g(θ)·w are C¹ in θ, and dy/dθ = w_h(θ+ε) − w_h(θ−ε).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp


def hat_antiderivative(s: np.ndarray) -> np.ndarray:
    """C(s) = ∫_{−∞}^{s} max(0, 1 − |r|) dr, a C¹ ramp from 0 (s ≤ −1) to 1 (s ≥ 1)."""
    s = np.clip(s, -1.0, 1.0)
    return np.where(s <= 0.0, 0.5 * (1.0 + s) ** 2, 1.0 - 0.5 * (1.0 - s) ** 2)


def box_load(theta: float, eps: float, dx: float, n_cells: int) -> tuple[int, np.ndarray]:
    """Exact g_j = ∫_{θ−ε}^{θ+ε} φ_j dx as (first unknown index, values); zero outside [0, l]."""
    a, b = theta - eps, theta + eps
    j_lo = max(1, math.floor(a / dx))
    j_hi = min(n_cells - 1, math.ceil(b / dx))
    if j_hi < j_lo:
        return 0, np.zeros(0)
    xj = np.arange(j_lo, j_hi + 1) * dx
    vals = dx * (hat_antiderivative((b - xj) / dx) - hat_antiderivative((a - xj) / dx))
    return j_lo - 1, vals


def point_values(w: np.ndarray, dx: float, xs: np.ndarray) -> np.ndarray:
    """w_h(xs) by linear interpolation of the interior values w, zero at and beyond the ends."""
    n = w.size + 1
    j = np.floor(np.asarray(xs, dtype=float) / dx)
    s = np.asarray(xs, dtype=float) / dx - j
    j = j.astype(np.int64)
    full = np.zeros(n + 2)
    full[1:n] = w
    # full[k] holds w(x_{k}) for k = 0..n, padded with one zero beyond x_n = l.
    inside = (j >= 0) & (j < n)
    jc = np.clip(j, 0, n - 1)
    val = (1.0 - s) * full[jc] + s * full[jc + 1]
    return np.where(inside, val, 0.0)


def mass_matvec(w: np.ndarray, dx: float) -> np.ndarray:
    """M w for the P1 mass matrix M = dx/6·tridiag(1, 4, 1)."""
    out = 4.0 * w
    out[1:] += w[:-1]
    out[:-1] += w[1:]
    return out * (dx / 6.0)


def stiffness_matvec(w: np.ndarray, dx: float) -> np.ndarray:
    """S w for the P1 stiffness matrix S = 1/dx·tridiag(−1, 2, −1) (S = −d²/dx² weakly)."""
    out = 2.0 * w
    out[1:] -= w[:-1]
    out[:-1] -= w[1:]
    return out / dx


def mass_and_stiffness(n_unknowns: int, dx: float) -> tuple[sp.csc_matrix, sp.csc_matrix]:
    """The sparse P1 mass matrix M and stiffness matrix S on the interior nodes."""
    one = np.ones(n_unknowns - 1)
    m = sp.diags([one, 4.0 * np.ones(n_unknowns), one], [-1, 0, 1]) * (dx / 6.0)
    s = sp.diags([-one, 2.0 * np.ones(n_unknowns), -one], [-1, 0, 1]) / dx
    return sp.csc_matrix(m), sp.csc_matrix(s)


def l2_norm(w: np.ndarray, dx: float) -> float:
    """‖w_h‖_{L2(0,l)} = sqrt(wᵀ M w), exact for the P1 field."""
    return math.sqrt(max(0.0, float(w @ mass_matvec(w, dx))))
