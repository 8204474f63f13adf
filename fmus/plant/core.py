"""The plant stepper: TR-BDF2 in time on the P1 semi-discretisation, in its sine basis.

Semi-discrete system on the interior nodes (M mass, S stiffness, g the box loads):

    M w' = A w + a3 M w(t − τ(t)) + Σ_i g(θ_i(t)) u_i,   A = −a1 S + a2 M.

On the uniform grid with Dirichlet ends M and S share the sine eigenvectors (`space`), so
with w = V c the system is diagonal, mode by mode:

    μ_k c_k' = α_k c_k + a3 μ_k c_k(t − τ(t)) + ĝ_k,   α_k = −a1 σ_k + a2 μ_k,  ĝ = (2/N) V g.

The state and the delay history are the coefficients c. Each internal step dt is TR-BDF2 with
γ = 2 − √2 (L-stable, second order); its two stages, whose matrix is M − (1 − 1/√2)·dt·A,
are divisions by μ_k − (1 − 1/√2)·dt·α_k. Only the box drive needs a transform (one batched
real FFT for all the stages of a communication step), and the outputs an inverse one (once
per state). The delayed term is read from the history (linear in time, second order); when
τ(t) is shorter than the step it is predicted and then corrected once with the freshly
computed end-of-step coefficients. numpy only: scipy is never imported on this path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from fmus.common.errors import InputError, finite_inputs, finite_rows
from fmus.common.steps import step_count
from fmus.plant.buffer import BufferCheckpoint, HistoryBuffer
from fmus.plant.space import (
    box_drive,
    cell_offsets,
    cell_pairs,
    cell_values,
    dst1_of_padded,
    mass_matvec,
    padded,
    probe_field,
    rfft,
    sine_eigenvalues,
)

if TYPE_CHECKING:
    from collections.abc import Mapping

    from fmus.plant.config import PlantConfig

_GAMMA = 2.0 - math.sqrt(2.0)
_D = 1.0 - 1.0 / math.sqrt(2.0)  # = γ/2 = (1−γ)/(2−γ): both stages share one matrix
_BDF_A = 1.0 / (_GAMMA * (2.0 - _GAMMA))
_BDF_B = (1.0 - _GAMMA) ** 2 / (_GAMMA * (2.0 - _GAMMA))
#: stage factors kept, by (dt, m): a variable communication step recurs on a few sizes
_MAX_FACTORS = 16
#: history shapes whose loads are kept (a table's rows are used two at a time, in order)
_MAX_HISTORY_LOADS = 4
#: Above this many cells the rows of a transform go one by one: numpy's batched real FFT is
#: slower than separate ones once a row no longer fits the caches (measured: 2 rows of 2·8000).
_BATCH_CELLS = 6000


def mode_growth_rate(a1: float, a2: float, a3: float, l: float, k: int, tau: float) -> complex:
    """Rightmost root λ of λ = c + a3·e^{−λτ}, c = −a1(kπ/l)² + a2: λ = c + W0(a3 τ e^{−cτ})/τ.

    For tests and analysis; scipy is imported here, not by the plant's run-time path.
    """
    c = -a1 * (k * math.pi / l) ** 2 + a2
    if a3 == 0.0:
        return complex(c)
    if tau == 0.0:
        return complex(c + a3)
    from scipy.special import lambertw

    return complex(c + lambertw(a3 * tau * math.exp(-c * tau), 0) / tau)


class PlantOutputs(NamedTuple):
    """Outputs at the current time and box positions."""

    y: np.ndarray
    w_minus: np.ndarray
    w_plus: np.ndarray
    w_norm: float
    w_profile: np.ndarray


@dataclass(frozen=True)
class _Stages:
    """Per-mode factors of one TR-BDF2 step dt. With den = μ − D·dt·α the two stages are

        c_γ = p·c0 + q·(F0 + Fγ),   c1 = r·(BA·c_γ − BB·c0) + q·F1
        p = (μ + D·dt·α)/den,  q = D·dt/den,  r = μ/den,

    eliminated into c1 = P·c0 + Q·(F0 + Fγ) + q·F1 with P = r·(BA·p − BB), Q = BA·r·q.
    F = K + a3·μ·c_d splits into the known transforms K and the delayed coefficients c_d,
    so Qa = a3·μ·Q and qa = a3·μ·q. K = −(2/N)·S with S the raw spectrum of the drive rows
    (`_drive_spectrum`), so Qd = −(2/N)·Q and qd = −(2/N)·q multiply S directly.
    """

    P: np.ndarray
    Qd: np.ndarray  # Q and q times the analysis scale −2/N of the raw drive spectrum
    qd: np.ndarray
    Qa: np.ndarray
    qa: np.ndarray
    offsets: np.ndarray  # stage offsets from t: s0, s0 + γ·dt, s1, …, h
    offset_list: list[float]  # the same, as Python floats
    use_offsets: np.ndarray  # (3m,) the stage offsets of the drive rows' terms …
    use_rows: np.ndarray  # … and the row each goes to: s0, sγ → 2j; s1 → 2j + 1


class PlantCore:
    """State and stepper of the delayed reaction–diffusion plant on [0, l]."""

    def __init__(self, cfg: PlantConfig, t0: float = 0.0) -> None:
        self.cfg = cfg
        self.t0 = float(t0)
        self.dx = cfg.dx
        self.nodes = np.arange(1, cfg.n_cells) * self.dx
        self.profile_x = np.arange(1, cfg.n_profile + 1) * cfg.l / (cfg.n_profile + 1)
        # The profile points never move: their cells and offsets in them, found once.
        self._profile_j, self._profile_f = cell_offsets(self.profile_x, self.dx, cfg.n_cells)
        self._mu, sigma = sine_eigenvalues(cfg.n_cells, self.dx)
        self._alpha = -cfg.a1 * sigma + cfg.a2 * self._mu
        self._analysis = 2.0 / cfg.n_cells  # c = (2/N)·DST-I(w)
        self._norm_weights = 0.5 * cfg.n_cells * self._mu  # wᵀMw = Σ (N/2) μ_k c_k²
        self._stages: dict[tuple[float, int], _Stages] = {}
        #: a3·M·φ_k as zero-padded drive rows, per shape k of the history (`_history_load`)
        self._history_loads: dict[int, np.ndarray] = {}
        self._buffer = HistoryBuffer(cfg.n_unknowns, cfg.delay.tau_max, cfg.dt_max)
        self._buffer.push(self.t0, dst1_of_padded(padded(self._history(self.t0)), self._analysis))
        self._full: np.ndarray | None = None
        self._padded = np.zeros(2 * cfg.n_cells)
        self._nodal_spectrum = np.empty(cfg.n_cells + 1, dtype=complex)
        self._full_buffer = np.zeros(cfg.n_cells + 1)
        self._cells = cell_pairs(self._full_buffer)  # a view: it follows every state
        #: the forward transforms' output, by number of rows (reused every step)
        self._spectra: dict[int, np.ndarray] = {}
        self._zeros = np.zeros(cfg.n_agents)
        self._scratch = np.empty(cfg.n_unknowns)  # the step's products (`_tr_bdf2`)
        self.theta_box = np.zeros(cfg.n_agents)
        self._outside_reported: set[int] = set()
        # The box edges θ − ε, θ + ε: the outputs that move with θ (one add fills both rows).
        self._probe = np.empty((2, cfg.n_agents))
        self._edges = np.array([[-cfg.eps], [cfg.eps]])
        # What the outputs need of the current field alone (its cumulative sums, ‖w‖ and the
        # profile), made once per state: a θ set between steps only re-reads the boxes.
        self._per_state: tuple[np.ndarray, float, np.ndarray] | None = None

    # -- state ------------------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Time of the current field [s]."""
        return self._buffer.latest_time

    @property
    def coefficients(self) -> np.ndarray:
        """Current sine coefficients c_k, w_j = Σ_k c_k sin(πjk/N) (a view)."""
        return self._buffer.latest

    @property
    def field(self) -> np.ndarray:
        """Current interior nodal values w(t, x_j) (a view of a buffer the next state reuses:
        copy it to keep it; do not modify)."""
        return self._nodal()[1:-1]

    def _nodal(self) -> np.ndarray:
        """w at the nodes 0..N (zeros at both ends): one inverse transform per state."""
        if self._full is None:
            n_cells = self.cfg.n_cells
            z = self._padded  # its zeros (0, and N on) are never written
            z[1:n_cells] = self._buffer.latest
            # Into the same buffers every time (they stay in the caches); the ends stay 0.
            full = self._full_buffer
            spectrum = rfft(z, self._nodal_spectrum)
            np.negative(spectrum[1:n_cells].imag, out=full[1:n_cells])
            self._full = full
        return self._full

    @property
    def history_nbytes(self) -> int:
        """Bytes held by the delay history buffer."""
        return self._buffer.nbytes

    def snapshot(self) -> dict[str, Any]:
        """The whole state, restorable bit-exactly by `restore`: the history as a checkpoint
        of the buffer (copy on write: `history.to_arrays()` gives its rows) and copies of the
        rest."""
        return {
            "history": self._buffer.checkpoint(),
            "theta_box": self.theta_box.copy(),
            "outside_reported": np.array(sorted(self._outside_reported), dtype=np.int64),
        }

    def restore(self, snap: Mapping[str, Any]) -> None:
        """Return to a state taken by `snapshot` (its history a checkpoint), or read back from
        its arrays ("times", "coefficients": what a serialized state holds), of a core with the
        same configuration.

        InputError("state", …) for anything `snapshot` cannot have made (the arrays may come
        from the host's bytes); nothing changes then: every check comes before the first change.
        """
        history = snap.get("history")
        checkpoint = isinstance(history, BufferCheckpoint)
        for key in (() if checkpoint else ("times", "coefficients")) + (
            "theta_box",
            "outside_reported",
        ):
            if key not in snap:
                raise InputError("state", f"holds no {key} of the plant's field")
        theta_box = np.asarray(snap["theta_box"])
        reported = np.asarray(snap["outside_reported"])
        n, m = self.cfg.n_agents, self.cfg.n_unknowns
        if not checkpoint:
            rows = np.asarray(snap["coefficients"])
            times = np.asarray(snap["times"])
            if rows.dtype.kind != "f" or rows.ndim != 2 or rows.shape[0] < 1 or rows.shape[1] != m:
                raise InputError(
                    "state",
                    f"holds coefficients of {rows.dtype} and shape {rows.shape}, not real (·, {m})",
                )
            if not np.isfinite(rows).all():
                raise InputError(
                    "state", "holds a field that is not finite (a state taken after an overflow)"
                )
            if (
                times.dtype.kind != "f"
                or times.shape != (rows.shape[0],)
                or not (np.isfinite(times).all() and (np.diff(times) >= 0.0).all())
            ):
                raise InputError(
                    "state",
                    f"holds {times.size} field times that are not {rows.shape[0]} finite times "
                    "in order",
                )
        if (
            theta_box.dtype.kind != "f"
            or theta_box.shape != (n,)
            or not np.isfinite(theta_box).all()
        ):
            raise InputError("state", f"holds box positions that are not {n} finite numbers")
        if (
            reported.dtype.kind not in "iu"
            or reported.ndim != 1
            or not ((reported >= 0) & (reported < n)).all()
        ):
            raise InputError("state", f"holds agent numbers that are not in 0..{n - 1}")
        if checkpoint:
            self._buffer.rollback(history)  # type: ignore[arg-type]  # checked above
        else:
            self._buffer.restore(times.astype(float), rows.astype(float))
        self._full = self._per_state = None
        self.theta_box = theta_box.astype(float).copy()
        self._outside_reported = {int(i) for i in reported}

    # -- stepping -------------------------------------------------------------------------------
    def set_positions(self, theta: np.ndarray) -> list[str]:
        """Place the boxes at θ (e.g. new inputs); returns warnings to log once."""
        theta = self._check("theta", theta)
        self.theta_box = theta.copy()
        return self._outside_warnings(theta)

    def step(
        self,
        t: float,
        h: float,
        theta: np.ndarray,
        theta_dot: np.ndarray,
        u: np.ndarray,
        u_rate: np.ndarray | None = None,
    ) -> list[str]:
        """Advance from t to t + h with boxes at θ + θ'·(s − t) and u + u̇·(s − t) (u̇ = 0:
        held); returns the warnings to log once."""
        n = self.cfg.n_agents
        raw = (theta, theta_dot, u, self._zeros if u_rate is None else u_rate)
        ins = finite_rows(raw, n)  # one check of all four on the way in
        if ins is None:  # the slow path converts them, and names the culprit
            keys = ("theta", "theta_dot", "u", "du/dt")
            ins = np.array([self._check(k, v) for k, v in zip(keys, raw, strict=True)])
        theta, theta_dot = ins[0], ins[1]
        if not (math.isfinite(h) and h > 0.0):
            raise InputError("communicationStepSize", f"= {h} must be finite and > 0")
        if not math.isfinite(t) or abs(t - self.t) > 1e-9 * max(1.0, abs(t)):
            raise InputError(
                "currentCommunicationPoint",
                f"= {t!r} does not continue from the plant's time {self.t!r}",
            )
        warnings = self._outside_warnings(theta)
        m = int(step_count(h / self.cfg.dt_max))  # the model checked it is finite
        st = self._factors(h / m, m)
        times = [t + offset for offset in st.offset_list]  # 2m + 1 floats: a list is quicker
        times[-1] = t + h
        td, known = self._forcing(times, st, ins)
        for j in range(m):
            kj = None if known is None else known[2 * j : 2 * j + 2]
            c1 = self._tr_bdf2(st, times[2 * j : 2 * j + 3], td[2 * j : 2 * j + 3], kj)
            self._buffer.push(times[2 * j + 2], c1)
        self._full = self._per_state = None
        end = theta + theta_dot * h
        warnings += self._outside_warnings(end)
        self.theta_box = end
        return warnings

    def _forcing(
        self, times: list[float], st: _Stages, ins: np.ndarray
    ) -> tuple[list[float | None], np.ndarray | None]:
        """The part of every stage's forcing that does not depend on the step's own result.

        `ins` holds the rows θ, θ', u, u̇ of the step. Returns (td, known). td[r] = s_r − τ(s_r)
        where the delayed term comes from the stored coefficients (None where there is none to
        read: a3 = 0, or s_r − τ(s_r) ≤ t0, when the history φ is used instead).
        known[2j] = K(s0) + K(s0 + γdt) and known[2j + 1] = K(s1) for internal step j, as raw
        spectra (`_drive_spectrum`), where K is the transformed box drive plus a3·M·φ(s − τ(s)):
        the two stage-0 rows are summed before the transform, which is linear, so a step costs
        two transforms (known is None when every row is zero). The box drive of all stages is
        built at once and summed into those rows in the scatter itself.
        """
        a3, t0, delay = self.cfg.a3, self.t0, self.cfg.delay
        td: list[float | None] = [None] * len(times)
        past = []
        if a3 != 0.0:
            for r, s in enumerate(times):
                x = s - delay(s)
                if x > t0:
                    td[r] = x
                else:
                    past.append((r, x))
        acting = np.count_nonzero(ins[2:]) > 0  # u or u̇ (count_nonzero: no Python wrapper)
        if not (acting or past):
            return td, None
        n_cells, rows = self.cfg.n_cells, len(times) - 1
        if acting:
            # θ + θ'·s and u + u̇·s at every stage offset s, both at once.
            moved = ins[0::2, None, :] + st.use_offsets[:, None] * ins[1::2, None, :]
            z = box_drive(
                moved[0],
                moved[1],
                st.use_rows,
                rows,
                self.cfg.eps,
                self.dx,
                n_cells,
            )
        else:
            z = np.zeros((rows, 2 * n_cells))
        for r, x in past:
            load = self._history_load(x)
            # Stage 2j + 1 belongs to row 2j; stage 2j to row 2j (as s0) and 2j − 1 (as s1).
            for target in (r - 1,) if r % 2 else (r, r - 1):
                if 0 <= target < rows:
                    z[target] += load
        return td, self._drive_spectrum(z)

    def _drive_spectrum(self, z: np.ndarray) -> np.ndarray:
        """−DST-I of the zero-padded rows z unscaled, as a view into a buffer reused every
        step: the stage factors Qd, qd carry the analysis scale −2/N."""
        rows, n_cells = z.shape[0], self.cfg.n_cells
        spectrum = self._spectra.get(rows)
        if spectrum is None:
            spectrum = self._spectra[rows] = np.empty((rows, n_cells + 1), dtype=complex)
        if n_cells > _BATCH_CELLS:
            for r in range(rows):
                rfft(z[r], spectrum[r])
        else:
            rfft(z, spectrum)
        return spectrum[:, 1:n_cells].imag

    def _tr_bdf2(
        self,
        st: _Stages,
        times: list[float],
        td: list[float | None],
        known: np.ndarray | None,
    ) -> np.ndarray:
        """One TR-BDF2 step over times = (s0, s0 + γ·dt, s1), from the newest stored row.

        The result is written into the buffer's next row (`HistoryBuffer.next_row`: pushed
        without a copy), the products into one scratch row: a step allocates no row."""
        buf, tmp = self._buffer, self._scratch
        c0 = buf.latest
        s0, s1 = times[0], times[2]
        c1 = np.multiply(st.P, c0, out=buf.next_row())
        if known is not None:
            c1 += np.multiply(st.Qd, known[0], out=tmp)
            c1 += np.multiply(st.qd, known[1], out=tmp)
        if td[0] is None and td[1] is None and td[2] is None:
            return c1
        xg, x1 = td[1], td[2]
        if not ((xg is not None and xg > s0) or (x1 is not None and x1 > s0)):
            # The common case: every delayed time is in the stored past.
            at = buf.at
            d0, dg, d1 = (None if x is None else at(x) for x in td)
            return self._add_delayed(c1, st, d0, dg, d1)
        c_end = self._extrapolate(s1)
        for _ in range(2):
            d0, dg, d1 = (None if x is None else self._delayed(x, s0, s1, c_end) for x in td)
            c_end = self._add_delayed(c1.copy(), st, d0, dg, d1)
        return c_end

    def _add_delayed(
        self,
        c: np.ndarray,
        st: _Stages,
        d0: np.ndarray | None,
        dg: np.ndarray | None,
        d1: np.ndarray | None,
    ) -> np.ndarray:
        """c += Qa·(d0 + dγ) + qa·d1, the delayed terms at the stage times (None: none there),
        the products in the scratch row; returns c."""
        tmp = self._scratch
        if d0 is not None and dg is not None:
            c += np.multiply(st.Qa, np.add(d0, dg, out=tmp), out=tmp)
        elif d0 is not None:
            c += np.multiply(st.Qa, d0, out=tmp)
        elif dg is not None:
            c += np.multiply(st.Qa, dg, out=tmp)
        if d1 is not None:
            c += np.multiply(st.qa, d1, out=tmp)
        return c

    def _delayed(self, td: float, s0: float, s1: float, c_end: np.ndarray) -> np.ndarray:
        """c(td) from the stored coefficients; inside the current step it interpolates towards
        c_end (the predicted, then the corrected end of the step)."""
        if td <= s0:
            return self._buffer.at(td)
        r = (td - s0) / (s1 - s0)
        return (1.0 - r) * self._buffer.latest + r * c_end

    def _extrapolate(self, s1: float) -> np.ndarray:
        """Linear extrapolation of the coefficients to s1 from the last two rows (the
        predictor)."""
        buf = self._buffer
        if len(buf) < 2:
            return buf.latest.copy()
        c1 = buf.latest
        t1, t0 = buf.time_at(-1), buf.time_at(-2)
        c0 = buf.at(t0)
        r = (s1 - t1) / (t1 - t0)
        return c1 + r * (c1 - c0)

    def _history(self, t: float) -> np.ndarray:
        return np.asarray(self.cfg.history(t - self.t0, self.nodes, self.cfg.l), dtype=float)

    def _history_load(self, t: float) -> np.ndarray:
        """a3·M·φ(t − t0) as a zero-padded drive row: φ = Σ_k a_k(t)·φ_k (`history.terms`), and
        a3·M·φ_k is made once per shape k (the few last used are kept: a table's rows go by)."""
        load: np.ndarray | None = None
        for k, weight in self.cfg.history.terms(t - self.t0):
            base = self._history_loads.get(k)
            if base is None:
                if len(self._history_loads) >= _MAX_HISTORY_LOADS:
                    self._history_loads.pop(next(iter(self._history_loads)))
                shape = self.cfg.history.shape(k, self.nodes, self.cfg.l)
                base = padded(self.cfg.a3 * mass_matvec(np.asarray(shape, dtype=float), self.dx))
                base.flags.writeable = False
                self._history_loads[k] = base
            if load is None:
                load = weight * base
            else:
                load += weight * base
        return np.zeros(2 * self.cfg.n_cells) if load is None else load

    def _factors(self, dt: float, m: int) -> _Stages:
        st = self._stages.get((dt, m))
        if st is None:
            if len(self._stages) >= _MAX_FACTORS:
                self._stages.pop(next(iter(self._stages)))
            mu, alpha = self._mu, self._alpha
            den = mu - (_D * dt) * alpha
            p = (mu + (_D * dt) * alpha) / den
            q = (_D * dt) / den
            r = mu / den
            big_q = _BDF_A * r * q
            a3mu = self.cfg.a3 * mu
            # The 2m + 1 stage offsets s0, s0 + γdt, s1, s1 + γdt, …, m·dt from t.
            offsets = np.empty(2 * m + 1)
            offsets[0::2] = np.arange(m + 1) * dt
            offsets[1::2] = (np.arange(m) + _GAMMA) * dt
            j = np.arange(m)
            uses = np.stack((2 * j, 2 * j + 1, 2 * j + 2), axis=1).ravel()
            st = _Stages(
                P=r * (_BDF_A * p - _BDF_B),
                Qd=-self._analysis * big_q,
                qd=-self._analysis * q,
                Qa=a3mu * big_q,
                qa=a3mu * q,
                offsets=offsets,
                offset_list=offsets.tolist(),
                use_offsets=offsets[uses],
                use_rows=np.stack((2 * j, 2 * j, 2 * j + 1), axis=1).ravel(),
            )
            self._stages[dt, m] = st
        return st

    # -- outputs -------------------------------------------------------------------------------
    def outputs(self) -> PlantOutputs:
        """y, w(θ ∓ ε), ‖w‖ and the profile, at the current boxes θ_box."""
        full = self._nodal()
        if self._per_state is None:
            c = self._buffer.latest
            norm2 = float(np.dot(self._norm_weights * c, c))
            profile = cell_values(self._cells, self._profile_j, self._profile_f)[0]
            self._per_state = (full.cumsum(), math.sqrt(max(0.0, norm2)), profile)
        sums, w_norm, w_profile = self._per_state
        eps, n = self.cfg.eps, self.cfg.n_agents
        probe = np.add(self._edges, self.theta_box, out=self._probe).reshape(-1)
        exact = self.cfg.sensor == "exact"
        vals, integrals = probe_field(
            full, self.dx, probe, 2 * n if exact else 0, sums, self._cells
        )
        w_minus, w_plus = vals[:n], vals[n:]
        # y = ∫_{θ−ε}^{θ+ε} w_h from the integrals to both edges, or the two-point rule.
        if exact:
            assert integrals is not None
            y = integrals[n:] - integrals[:n]
        else:
            y = eps * (w_minus + w_plus)
        return PlantOutputs(y=y, w_minus=w_minus, w_plus=w_plus, w_norm=w_norm, w_profile=w_profile)

    # -- checks --------------------------------------------------------------------------------
    def _check(self, key: str, values: np.ndarray) -> np.ndarray:
        return finite_inputs(key, values, self.cfg.n_agents)

    def _outside_warnings(self, theta: np.ndarray) -> list[str]:
        out: list[str] = []
        # Python's min and max of the list beat numpy's reductions on a few elements; θ is
        # finite or ±inf here (checked, or θ + θ'·h), never NaN, which they would mishandle.
        values = theta.tolist()
        if min(values) >= 0.0 and max(values) <= self.cfg.l:
            return out
        for i, th in enumerate(theta):
            if (th < 0.0 or th > self.cfg.l) and i not in self._outside_reported:
                self._outside_reported.add(i)
                out.append(
                    f"theta[{i + 1}] = {th:g} is outside the domain [0, {self.cfg.l:g}]; "
                    "its box acts on the part inside (reported once)"
                )
        return out
