"""The plant stepper: TR-BDF2 in time on the P1 semi-discretisation, with a delay buffer.

Semi-discrete system on the interior nodes (M mass, S stiffness):

    M w' = A w + a3 M w(t − τ(t)) + Σ_i g(θ_i(t)) u_i,   A = −a1 S + a2 M.

Each internal step dt uses TR-BDF2 with γ = 2 − √2, which is L-stable (no ringing of the stiff
diffusion modes at any dt) and second order. Both stages solve with the same matrix
M − (1 − 1/√2)·dt·A, factorised once per distinct dt. The delayed term is read from the history
buffer (linear in time, second order); when τ(t) is shorter than the step it is predicted and
then corrected once with the freshly computed end-of-step field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse.linalg as spla
from scipy.special import lambertw

from fmus.common.errors import InputError, finite_inputs
from fmus.plant.buffer import HistoryBuffer
from fmus.plant.space import box_load, l2_norm, mass_and_stiffness, mass_matvec, point_values

if TYPE_CHECKING:
    from fmus.plant.config import PlantConfig

_GAMMA = 2.0 - math.sqrt(2.0)
_D = 1.0 - 1.0 / math.sqrt(2.0)  # = γ/2 = (1−γ)/(2−γ): both stages share one matrix
_BDF_A = 1.0 / (_GAMMA * (2.0 - _GAMMA))
_BDF_B = (1.0 - _GAMMA) ** 2 / (_GAMMA * (2.0 - _GAMMA))
_MAX_FACTORS = 4


def mode_growth_rate(a1: float, a2: float, a3: float, l: float, k: int, tau: float) -> complex:
    """Rightmost root λ of λ = c + a3·e^{−λτ}, c = −a1(kπ/l)² + a2: λ = c + W0(a3 τ e^{−cτ})/τ."""
    c = -a1 * (k * math.pi / l) ** 2 + a2
    if a3 == 0.0:
        return complex(c)
    if tau == 0.0:
        return complex(c + a3)
    return complex(c + lambertw(a3 * tau * math.exp(-c * tau), 0) / tau)


@dataclass(frozen=True)
class PlantOutputs:
    """Outputs at the current time and box positions."""

    y: np.ndarray
    w_minus: np.ndarray
    w_plus: np.ndarray
    w_norm: float
    w_profile: np.ndarray


class PlantCore:
    """State and stepper of the delayed reaction–diffusion plant on [0, l]."""

    def __init__(self, cfg: PlantConfig, t0: float = 0.0) -> None:
        self.cfg = cfg
        self.t0 = float(t0)
        n = cfg.n_unknowns
        self.dx = cfg.dx
        self.nodes = np.arange(1, cfg.n_cells) * self.dx
        self.profile_x = np.arange(1, cfg.n_profile + 1) * cfg.l / (cfg.n_profile + 1)
        m, s = mass_and_stiffness(n, self.dx)
        self._m = m
        self._a = (-cfg.a1) * s + cfg.a2 * m
        self._factors: dict[float, spla.SuperLU] = {}
        self._buffer = HistoryBuffer(n, cfg.delay.tau_max, cfg.dt_max)
        self._buffer.push(self.t0, self._history(self.t0))
        self.theta_box = np.zeros(cfg.n_agents)
        self._outside_reported: set[int] = set()

    # -- state ------------------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Time of the current field [s]."""
        return self._buffer.latest_time

    @property
    def field(self) -> np.ndarray:
        """Current interior nodal values w(t, x_j) (a view)."""
        return self._buffer.latest

    @property
    def history_nbytes(self) -> int:
        """Bytes held by the delay history buffer."""
        return self._buffer.nbytes

    def snapshot(self) -> dict[str, np.ndarray]:
        """A deep copy of the whole state, restorable bit-exactly by `restore`."""
        return {
            "times": self._buffer.ordered_times(),
            "fields": self._buffer.ordered_fields(),
            "theta_box": self.theta_box.copy(),
            "outside_reported": np.array(sorted(self._outside_reported), dtype=np.int64),
        }

    def restore(self, snap: dict[str, np.ndarray]) -> None:
        """Return to a state taken by `snapshot` (of a core with the same configuration)."""
        fields = np.asarray(snap["fields"], dtype=float)
        if fields.ndim != 2 or fields.shape[1] != self.cfg.n_unknowns:
            raise InputError(
                "state", f"holds fields of shape {fields.shape}, not (·, {self.cfg.n_unknowns})"
            )
        self._buffer.restore(np.asarray(snap["times"], dtype=float), fields)
        self.theta_box = np.asarray(snap["theta_box"], dtype=float).copy()
        self._outside_reported = {int(i) for i in snap["outside_reported"]}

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
        theta = self._check("theta", theta)
        theta_dot = self._check("theta_dot", theta_dot)
        u = self._check("u", u)
        u_rate = np.zeros_like(u) if u_rate is None else self._check("du/dt", u_rate)
        if not (math.isfinite(h) and h > 0.0):
            raise InputError("communicationStepSize", f"= {h} must be finite and > 0")
        if not math.isfinite(t) or abs(t - self.t) > 1e-9 * max(1.0, abs(t)):
            raise InputError(
                "currentCommunicationPoint",
                f"= {t!r} does not continue from the plant's time {self.t!r}",
            )
        warnings = self._outside_warnings(theta)
        m = max(1, math.ceil(h / self.cfg.dt_max - 1e-9))
        dt = h / m
        lu = self._factor(dt)
        for j in range(m):
            s0 = t + j * dt
            s1 = t + h if j == m - 1 else t + (j + 1) * dt
            self._buffer.push(s1, self._tr_bdf2(lu, s0, s1, t, theta, theta_dot, u, u_rate))
        end = theta + theta_dot * h
        warnings += self._outside_warnings(end)
        self.theta_box = end
        return warnings

    def _tr_bdf2(
        self,
        lu: spla.SuperLU,
        s0: float,
        s1: float,
        t: float,
        theta: np.ndarray,
        theta_dot: np.ndarray,
        u: np.ndarray,
        u_rate: np.ndarray,
    ) -> np.ndarray:
        dt = s1 - s0
        sg = s0 + _GAMMA * dt
        w0 = self._buffer.latest
        mw0 = mass_matvec(w0, self.dx)
        aw0 = self._a @ w0
        drive = [self._drive(s, t, theta, theta_dot, u + u_rate * (s - t)) for s in (s0, sg, s1)]
        needs_future = any(s - self.cfg.delay(s) > s0 for s in (sg, s1))
        w_end = self._extrapolate(s1) if needs_future else None
        for _ in range(2 if needs_future else 1):
            f0, fg, f1 = (
                self._forcing(s, s0, s1, w_end) + d
                for s, d in zip((s0, sg, s1), drive, strict=True)
            )
            wg = lu.solve(mw0 + (_D * dt) * (aw0 + f0 + fg))
            rhs = mass_matvec(_BDF_A * wg - _BDF_B * w0, self.dx) + (_D * dt) * f1
            w_end = lu.solve(rhs)
        return w_end

    def _drive(
        self, s: float, t: float, theta: np.ndarray, theta_dot: np.ndarray, u: np.ndarray
    ) -> np.ndarray:
        """Σ_i g(θ_i + θ_i'(s − t)) u_i."""
        out = np.zeros(self.cfg.n_unknowns)
        for th, thd, ui in zip(theta, theta_dot, u, strict=True):
            if ui != 0.0:
                lo, g = box_load(th + thd * (s - t), self.cfg.eps, self.dx, self.cfg.n_cells)
                out[lo : lo + g.size] += g * ui
        return out

    def _forcing(self, s: float, s0: float, s1: float, w_end: np.ndarray | None) -> np.ndarray:
        """a3 M w(s − τ(s)); inside the current step it interpolates towards w_end."""
        if self.cfg.a3 == 0.0:
            return np.zeros(self.cfg.n_unknowns)
        td = s - self.cfg.delay(s)
        if td <= self.t0:
            w = self._history(td)
        elif td <= s0 or w_end is None:
            w = self._buffer.at(td)
        else:
            r = (td - s0) / (s1 - s0)
            w = (1.0 - r) * self._buffer.latest + r * w_end
        return self.cfg.a3 * mass_matvec(w, self.dx)

    def _extrapolate(self, s1: float) -> np.ndarray:
        """Linear extrapolation of the field to s1 from the last two rows (the predictor)."""
        times = self._buffer.ordered_times()
        if times.size < 2:
            return self._buffer.latest.copy()
        w1 = self._buffer.latest
        w0 = self._buffer.at(times[-2])
        r = (s1 - times[-1]) / (times[-1] - times[-2])
        return w1 + r * (w1 - w0)

    def _history(self, t: float) -> np.ndarray:
        return np.asarray(self.cfg.history(t - self.t0, self.nodes, self.cfg.l), dtype=float)

    def _factor(self, dt: float) -> spla.SuperLU:
        lu = self._factors.get(dt)
        if lu is None:
            if len(self._factors) >= _MAX_FACTORS:
                self._factors.pop(next(iter(self._factors)))
            lu = spla.splu((self._m - (_D * dt) * self._a).tocsc())
            self._factors[dt] = lu
        return lu

    # -- outputs -------------------------------------------------------------------------------
    def outputs(self) -> PlantOutputs:
        """y, w(θ ∓ ε), ‖w‖ and the profile, at the current boxes θ_box."""
        w = self.field
        eps = self.cfg.eps
        w_minus = point_values(w, self.dx, self.theta_box - eps)
        w_plus = point_values(w, self.dx, self.theta_box + eps)
        if self.cfg.sensor == "two_point":
            y = eps * (w_minus + w_plus)
        else:
            y = np.empty(self.cfg.n_agents)
            for i, th in enumerate(self.theta_box):
                lo, g = box_load(th, eps, self.dx, self.cfg.n_cells)
                y[i] = float(g @ w[lo : lo + g.size])
        return PlantOutputs(
            y=y,
            w_minus=w_minus,
            w_plus=w_plus,
            w_norm=l2_norm(w, self.dx),
            w_profile=point_values(w, self.dx, self.profile_x),
        )

    # -- checks --------------------------------------------------------------------------------
    def _check(self, key: str, values: np.ndarray) -> np.ndarray:
        return finite_inputs(key, values, self.cfg.n_agents)

    def _outside_warnings(self, theta: np.ndarray) -> list[str]:
        out = []
        for i, th in enumerate(theta):
            if (th < 0.0 or th > self.cfg.l) and i not in self._outside_reported:
                self._outside_reported.add(i)
                out.append(
                    f"theta[{i + 1}] = {th:g} is outside the domain [0, {self.cfg.l:g}]; "
                    "its box acts on the part inside (reported once)"
                )
        return out
