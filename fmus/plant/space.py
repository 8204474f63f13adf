"""P1 finite elements on a uniform grid with Dirichlet ends, their sine basis, and the box.

Unknowns are the interior nodal values w_j = w(x_j), x_j = j·dx, j = 1..n (n = N − 1 for N
cells). The box b(x;θ) = 1 on [θ−ε, θ+ε] is integrated exactly against each hat function, so
the load g_j(θ) = ∫ b φ_j dx and the reading y = g(θ)·w are C¹ in θ, and
dy/dθ = w_h(θ+ε) − w_h(θ−ε).

The sine vectors v_k(j) = sin(πjk/N), k = 1..n, are eigenvectors of both P1 matrices,

    M v_k = μ_k v_k,  μ_k = dx/3·(2 + cos(πk/N)),      M = dx/6·tridiag(1, 4, 1)
    S v_k = σ_k v_k,  σ_k = 2/dx·(1 − cos(πk/N)),     S = 1/dx·tridiag(−1, 2, −1)

and V = [v_1 … v_n] is symmetric with V² = (N/2)·I. So w = V c ("synthesis", a DST-I) and
c = (2/N)·V w ("analysis"), each O(N log N) with numpy's real FFT of the zero-padded rows.
"""

from __future__ import annotations

import functools
import math
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from collections.abc import Callable


def hat_antiderivative(s: np.ndarray) -> np.ndarray:
    """C(s) = ∫_{−∞}^{s} max(0, 1 − |r|) dr, a C¹ ramp from 0 (s ≤ −1) to 1 (s ≥ 1).

    On [−1, 1] both quadratic pieces are 1/2 + s − s|s|/2.
    """
    s = np.clip(s, -1.0, 1.0)
    return 0.5 + s - 0.5 * s * np.abs(s)


# -- the sine transform -------------------------------------------------------------------------
def padded(x: np.ndarray) -> np.ndarray:
    """Rows z of length 2N with z_j = x_j (j = 1..N−1) and zeros elsewhere (`dst1_of_padded`)."""
    n = x.shape[-1]
    z = np.zeros((*x.shape[:-1], 2 * (n + 1)))
    z[..., 1 : n + 1] = x
    return z


def _numpy_rfft(z: np.ndarray, out: np.ndarray) -> np.ndarray:
    return np.fft.rfft(z, out=out)


def choose_rfft(module: Any) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """rfft(z, out): the real FFT of rows z of even length along the last axis, into out.

    numpy 2's np.fft.rfft is a Python wrapper around the gufunc `rfft_n_even` of
    numpy.fft._pocketfft_umath (`module`): called directly, with its core dimension the last
    axis and the unit scale, it gives the same numbers and saves the wrapper's argument
    handling (about 2 µs of a 10 µs transform of 2·1200 points, two per step). It is used
    when it gives np.fft.rfft's result to the bit on a probe; otherwise (numpy 1, or a numpy
    whose private gufunc differs) np.fft.rfft itself."""
    fn = getattr(module, "rfft_n_even", None)
    if fn is None:
        return _numpy_rfft
    probe = np.cos(np.arange(24.0).reshape(2, 12))
    try:
        got = np.empty((2, 7), dtype=complex)
        fn(probe, 1.0, out=got)
        ok = np.array_equal(got, np.fft.rfft(probe))
    except Exception:  # any failure of a private function means: use the public one
        ok = False
    if not ok:
        return _numpy_rfft
    return functools.partial(_gufunc_rfft, fn)


def _gufunc_rfft(fn: Any, z: np.ndarray, out: np.ndarray) -> np.ndarray:
    return fn(z, 1.0, out=out)


def _private_pocketfft() -> Any:
    try:
        from numpy.fft import _pocketfft_umath  # type: ignore[attr-defined]
    except ImportError:
        return None
    return _pocketfft_umath


#: rfft(z, out) for rows of even length (`choose_rfft`): the plant's transforms.
rfft = choose_rfft(_private_pocketfft())


def dst1_of_padded(z: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """scale·DST-I of the rows x whose zero-padded rows of length 2N are z (`padded`): k = 1..N−1.

    FFT(z)_k = Σ_j x_j e^{−iπjk/N}, so y_k = Σ_j x_j sin(πjk/N) = −Im FFT(z)_k.
    """
    big_n = z.shape[-1] // 2
    return np.fft.rfft(z)[..., 1:big_n].imag * -scale


def dst1(x: np.ndarray) -> np.ndarray:
    """DST-I along the last axis: y_k = Σ_{j=1}^{n} x_j sin(πjk/(n+1)), k = 1..n.

    (scipy.fft.dst(x, type=1) is 2·y.) Its own inverse up to the factor 2/(n+1).
    """
    return dst1_of_padded(padded(np.asarray(x, dtype=float)))


#: What an internal step costs at a slow transform length (2·n_cells with a prime factor p,
#: p² > 2·n_cells, for which numpy's FFT falls back to Bluestein's algorithm), in steps at a
#: fast length of as many cells: measured 1.5 at 1201 cells, 4.1 at 10007, 3.7 at 100003 and
#: 13.5 at 974271 (where the FFTs, most of a step, are 26 times slower).
_SLOW_STEP = ((2**19, 4.0), (2**63, 13.5))


def _prime_factors(n: int) -> list[int]:
    out, p = [], 2
    while p * p <= n:
        while n % p == 0:
            out.append(p)
            n //= p
        p += 1 if p == 2 else 2
    return [*out, n] if n > 1 else out


@functools.lru_cache(maxsize=64)  # asked once per step, of the same few sizes
def step_weight(n_cells: int) -> tuple[float, int]:
    """(w, p): what one internal step of n_cells cells costs, in steps of as many cells at a
    fast transform length, and the largest prime factor p of that length L = 2·n_cells.

    The sine transforms are FFTs of length L. Lengths whose prime factors are small (below
    √L) are fast, or within a factor 2 of the fastest, and count 1; a factor above √L makes
    numpy use Bluestein's algorithm and the step counts as _SLOW_STEP says."""
    length = 2 * n_cells
    largest = _prime_factors(length)[-1]
    if largest * largest <= length or length < 50:
        return 1.0, largest
    return next(w for below, w in _SLOW_STEP if length < below), largest


def sine_eigenvalues(n_cells: int, dx: float) -> tuple[np.ndarray, np.ndarray]:
    """(μ_k, σ_k), k = 1..N−1: the eigenvalues of M and S on the sine vectors."""
    cos = np.cos(np.pi * np.arange(1, n_cells) / n_cells)
    return dx / 3.0 * (2.0 + cos), 2.0 / dx * (1.0 - cos)


# -- the box --------------------------------------------------------------------------------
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


class _BoxLayout:
    """What `box_drive` needs of (ε, dx, N), made once: the box's half-width in cells, the window
    of span nodes from a box's first one (int64) with the (2, span) offsets −k and 2ε/dx − k that
    turn its left edge in that cell into (a − x_k)/dx and (b − x_k)/dx, and the rows' layout in
    the scatter (each row's margin and width), with each row list's first indices."""

    def __init__(self, eps: float, dx: float, n_cells: int) -> None:
        self.half = eps / dx
        self.span = math.ceil(2.0 * self.half) + 3
        self.margin = self.span + 1  # nodes from −margin on land in the row's own left margin
        self.width = self.margin + max(2 * n_cells, n_cells + self.span + 3)
        # a wholly beyond an end stays wholly beyond it: the clamp of a box's left edge
        self.lo, self.hi = -2.0 * self.half - 2.0, n_cells + 1.0
        k = np.arange(self.span)
        offsets = np.stack((-k, 2.0 * self.half - k)).astype(float)
        for a in (k, offsets):
            a.flags.writeable = False
        self.window, self.offsets = k, offsets
        self._bases: dict[bytes, np.ndarray] = {}

    def bases(self, row: np.ndarray) -> np.ndarray:
        """(row·width + margin)[:, None]: where each row's scatter starts (per row list)."""
        key = row.tobytes()
        base = self._bases.get(key)
        if base is None:
            if len(self._bases) >= 16:
                self._bases.clear()
            base = self._bases[key] = (np.asarray(row, dtype=np.int64) * self.width)[:, None]
            base += self.margin
            base.flags.writeable = False
        return base


@functools.lru_cache(maxsize=8)
def _box_layout(eps: float, dx: float, n_cells: int) -> _BoxLayout:
    return _BoxLayout(eps, dx, n_cells)


def box_drive(
    theta: np.ndarray,
    u: np.ndarray,
    row: np.ndarray,
    n_rows: int,
    eps: float,
    dx: float,
    n_cells: int,
) -> np.ndarray:
    """Zero-padded rows (n_rows, 2N) of the drives D_r = Σ_{s: row[s] = r} Σ_i u[s, i]·g(θ[s, i]).

    g(θ) is the exact P1 box load, g_j = ∫_{θ−ε}^{θ+ε} φ_j dx = dx·(C((b − x_j)/dx) −
    C((a − x_j)/dx)) with a, b = θ ∓ ε (`hat_antiderivative`; its constant cancels in the
    difference). A box touches the nodes ⌊a/dx⌋ … ⌊a/dx⌋ + span − 1 alone (span = ⌈2ε/dx⌉ + 3),
    so every box gets that window at once, both edges in one array, and one bincount sums the
    windows into their rows: O(span) per box, whatever n_cells. Only the interior nodes
    1..N−1 are unknowns: the others (the box partly or wholly beyond an end) are dropped.
    Terms that share a row are summed. θ is finite.
    """
    box = _box_layout(eps, dx, n_cells)
    # The box's left edge in cells, clamped where a box is far beyond an end (Python's min and
    # max of the list say when, for less than the clamp costs on arrays this small).
    a = theta * (1.0 / dx)
    a -= box.half
    edges = a.ravel().tolist()
    if min(edges) < box.lo or max(edges) > box.hi:
        np.maximum(a, box.lo, out=a)
        np.minimum(a, box.hi, out=a)
    first = np.floor(a)
    # (a − x_j)/dx and (b − x_j)/dx on the window, as (…, 2, span); C(s) − 1/2 = s·(1 − |s|/2)
    # on [−1, 1], and the two edges' difference is g/dx.
    s = (a - first)[..., None, None] + box.offsets
    np.maximum(s, -1.0, out=s)
    np.minimum(s, 1.0, out=s)
    s *= 1.0 - 0.5 * np.abs(s)
    g = s[..., 1, :] - s[..., 0, :]
    g *= (u * dx)[..., None]
    at = first.astype(np.int64)
    at += box.bases(row)
    at = at[..., None] + box.window
    width, margin = box.width, box.margin
    out = np.bincount(at.ravel(), weights=g.ravel(), minlength=n_rows * width)
    out = out.reshape(n_rows, width)[:, margin : margin + 2 * n_cells]
    out[:, 0] = 0.0  # the end nodes and beyond are no unknowns
    out[:, n_cells : n_cells + box.span + 2] = 0.0
    return out


def point_values(w: np.ndarray, dx: float, xs: np.ndarray) -> np.ndarray:
    """w_h(xs) by linear interpolation of the interior values w, zero at and beyond the ends."""
    full = np.zeros(w.size + 2)
    full[1:-1] = w
    return nodal_interpolation(full, dx, np.asarray(xs, dtype=float))


def nodal_interpolation(full: np.ndarray, dx: float, xs: np.ndarray) -> np.ndarray:
    """w_h(xs) from the nodal values at 0..N (`full`, zeros at both ends): zero beyond [0, l]."""
    return probe_field(full, dx, xs)[0]


def cell_offsets(xs: np.ndarray, dx: float, n_cells: int) -> tuple[np.ndarray, np.ndarray]:
    """(j, f): the cell j of each point x (clamped to [0, l]; the last cell holds l) and the
    offset f = x/dx − j ∈ [0, 1] in it."""
    x = xs / dx
    # Python's min and max of the list say whether a clamp is needed, for less than the
    # clamps cost on the few points probed every step (xs finite).
    values = x.ravel().tolist()
    if values and (min(values) < 0.0 or max(values) >= n_cells):
        x = np.minimum(np.maximum(x, 0.0), n_cells)
        j = np.minimum(x.astype(np.int64), n_cells - 1)
    else:
        j = x.astype(np.int64)
    return j, x - j


def cell_pairs(full: np.ndarray) -> np.ndarray:
    """(w_j, w_{j+1}) of every cell j = 0..N−1 of the nodal values `full` (0..N), as a
    read-only (N, 2) view of it: one gather then reads both ends of a cell."""
    step = full.strides[0]
    return np.lib.stride_tricks.as_strided(
        full, shape=(full.size - 1, 2), strides=(step, step), writeable=False
    )


def cell_values(cells: np.ndarray, j: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(w_h, w_j) at points in the cells j at offsets f (`cell_offsets`), from the cells' ends
    (`cell_pairs`): w_h = w_j + f·(w_{j+1} − w_j), with one gather for both ends."""
    ends = cells[j]
    wj = ends[:, 0]
    values = ends[:, 1] - wj
    values *= f
    values += wj
    return values, wj


def probe_field(
    full: np.ndarray,
    dx: float,
    xs: np.ndarray,
    n_integrals: int = 0,
    sums: np.ndarray | None = None,
    cells: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """(w_h(xs), ∫_0^{x} w_h for the first n_integrals points x of xs), both exact for the P1
    field whose nodal values at 0..N are `full` (zeros at the ends; w_h = 0 beyond [0, l]).
    `sums` is cumsum(full) and `cells` is cell_pairs(full) when the caller has them already.

    With x in cell j, f = x/dx − j: w_h(x) = w_j + f·(w_{j+1} − w_j) and, with the trapezoid
    sums to the node, ∫_0^{x_j} w_h = dx·(S_j − w_j/2) (S = cumsum(w), w_0 = 0), the cell's
    part to x adds dx·f·(w_j + w_h(x))/2: ∫_0^x w_h = dx·(S_j + (f·(w_j + w_h(x)) − w_j)/2).
    A box reading y = ∫_{θ−ε}^{θ+ε} w_h = g(θ)·w is the difference of two such integrals.
    """
    j, f = cell_offsets(xs, dx, full.size - 1)
    values, wj = cell_values(cell_pairs(full) if cells is None else cells, j, f)
    if not n_integrals:
        return values, None
    if sums is None:
        sums = np.cumsum(full)
    k = n_integrals
    if k < j.size:
        j, f, wj, v = j[:k], f[:k], wj[:k], values[:k]
    else:
        v = values
    half = wj + v
    half *= f
    half -= wj
    half *= 0.5
    integrals = sums[j]
    integrals += half
    integrals *= dx
    return values, integrals


def mass_matvec(w: np.ndarray, dx: float) -> np.ndarray:
    """M w for the P1 mass matrix M = dx/6·tridiag(1, 4, 1) (along the last axis)."""
    out = 4.0 * w
    out[..., 1:] += w[..., :-1]
    out[..., :-1] += w[..., 1:]
    return out * (dx / 6.0)


def stiffness_matvec(w: np.ndarray, dx: float) -> np.ndarray:
    """S w for the P1 stiffness matrix S = 1/dx·tridiag(−1, 2, −1) (S = −d²/dx² weakly)."""
    out = 2.0 * w
    out[..., 1:] -= w[..., :-1]
    out[..., :-1] -= w[..., 1:]
    return out / dx


def mass_and_stiffness(n_unknowns: int, dx: float):
    """The sparse P1 mass matrix M and stiffness matrix S on the interior nodes (scipy CSC).

    For analysis and benchmarks only: scipy is imported here, never on the plant's run path.
    """
    import scipy.sparse as sp

    one = np.ones(n_unknowns - 1)
    m = sp.diags([one, 4.0 * np.ones(n_unknowns), one], [-1, 0, 1]) * (dx / 6.0)
    s = sp.diags([-one, 2.0 * np.ones(n_unknowns), -one], [-1, 0, 1]) / dx
    return sp.csc_matrix(m), sp.csc_matrix(s)


def l2_norm(w: np.ndarray, dx: float) -> float:
    """‖w_h‖_{L2(0,l)} = sqrt(wᵀ M w), exact for the P1 field."""
    return math.sqrt(max(0.0, float(w @ mass_matvec(w, dx))))
