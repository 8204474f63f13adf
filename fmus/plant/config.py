"""The plant's validated configuration: physics, delay, history, discretisation, outputs."""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field

from fmus.common.errors import (
    ConfigError,
    require_finite,
    require_one_of,
    require_positive,
)
from fmus.plant.buffer import history_rows
from fmus.plant.delay import ConstantDelay, DelayProfile
from fmus.plant.history import History, ModeHistory, PaperHistory, TableHistory

#: Sensor models: the exact box integral, or the paper's two-point rule ε·(w(θ−ε) + w(θ+ε)).
SENSOR_MODELS = ("exact", "two_point")

#: log of the largest double: a magnitude e^x with x at or above it overflows.
_LOG_MAX = math.log(sys.float_info.max)

#: Largest grid the plant accepts: beyond it one step costs seconds and the history gigabytes.
MAX_CELLS = 1_000_000


@dataclass(frozen=True)
class PlantConfig:
    """∂w/∂t = a1 w_xx + a2 w + a3 w(t − τ(t)) + Σ b(x;θi) ui on [0, l], w(t,0) = w(t,l) = 0.

    Defaults are the paper's case (Jiang, Cui & Lou 2014, Sect. 4).
    """

    n_agents: int = 2
    l: float = 1.0
    a1: float = 0.003
    a2: float = 0.01
    a3: float = 0.01
    eps: float = 0.035
    delay: DelayProfile = field(default_factory=ConstantDelay)
    history: History = field(default_factory=PaperHistory)
    n_cells: int = 1200
    dt_max: float = 0.01
    sensor: str = "exact"
    n_profile: int = 101

    def __post_init__(self) -> None:
        if int(self.n_agents) != self.n_agents or self.n_agents < 1:
            raise ConfigError("n", f"= {self.n_agents} is invalid: at least one agent is needed")
        require_positive("l", self.l, "the domain length l")
        require_positive("a1", self.a1, "the diffusion coefficient a1")
        require_finite("a2", self.a2)
        require_finite("a3", self.a3)
        require_positive("eps", self.eps, "the box half-width ε")
        if 2.0 * self.eps >= self.l:
            raise ConfigError(
                "eps",
                f"= {self.eps:g} is invalid: the box [θ−ε, θ+ε] must fit in the domain, "
                f"so 2ε < l = {self.l:g}",
            )
        if int(self.n_cells) != self.n_cells:
            raise ConfigError("n_cells", f"= {self.n_cells} is not an integer")
        ratio = self.l / self.eps
        if not ratio <= MAX_CELLS:  # also when l/ε overflows
            raise ConfigError(
                "n_cells",
                f"= {self.n_cells} cannot resolve the box: the cell size l/n_cells must be ≤ ε, "
                f"so n_cells ≥ l/ε = {ratio:g} (l = {self.l:g}, ε = {self.eps:g}), beyond the "
                f"limit {MAX_CELLS}",
            )
        min_cells = max(4, math.ceil(ratio - 1e-9))
        if self.n_cells < min_cells:
            raise ConfigError(
                "n_cells",
                f"= {self.n_cells} is too small to resolve the box: the cell size l/n_cells must "
                f"be ≤ ε = {self.eps:g}, so n_cells ≥ {min_cells}",
            )
        if self.n_cells > MAX_CELLS:
            raise ConfigError("n_cells", f"= {self.n_cells} exceeds the limit {MAX_CELLS}")
        require_positive("dt_max", self.dt_max, "the largest internal step dt_max")
        require_one_of("sensor", self.sensor, SENSOR_MODELS)
        if int(self.n_profile) != self.n_profile or self.n_profile < 1:
            raise ConfigError("K", f"= {self.n_profile} is invalid: at least one profile point")
        if isinstance(self.history, ModeHistory):
            self._check_mode_history(self.history)
        if isinstance(self.history, TableHistory):
            t_lo, t_hi = self.history.t_range
            need = -self.delay.tau_max
            if t_lo > need + 1e-12 or t_hi < -1e-12:
                raise ConfigError(
                    "history_table",
                    f"covers t in [{t_lo:g}, {t_hi:g}] but must cover [−τ_max, 0] = [{need:g}, 0]",
                )

    def _check_mode_history(self, h: ModeHistory) -> None:
        """φ = A e^{λt} sin(kπx/l) must be a number on [−τ_max, 0]: its largest magnitude there,
        |A|·e^{max(0, −λ·τ_max)}, must be below the largest double."""
        if h.amp == 0.0:
            return
        log_amp = math.log(abs(h.amp))
        growth = max(0.0, -h.lam * self.delay.tau_max)
        if log_amp + growth >= _LOG_MAX:
            key = "history_amp" if log_amp > growth else "history_lambda"
            raise ConfigError(
                key,
                f"history_amp = {h.amp:g} and history_lambda = {h.lam:g} make the history "
                f"φ = A e^(λt) sin(kπx/l) overflow on [−τ_max, 0] = [{-self.delay.tau_max:g}, 0]: "
                f"|A| e^(−λ τ_max) = e^{log_amp + growth:.4g}, beyond the largest double",
            )

    @property
    def dx(self) -> float:
        """Cell size l/n_cells [m]."""
        return self.l / self.n_cells

    @property
    def n_unknowns(self) -> int:
        """Interior nodes n_cells − 1 (Dirichlet ends are not unknowns)."""
        return self.n_cells - 1

    @property
    def history_nbytes(self) -> float:
        """Bytes the delay history needs at the internal step dt_max (see history_nbytes)."""
        return history_nbytes(self.n_unknowns, self.delay.tau_max, self.dt_max)


def history_nbytes(n_unknowns: int, tau_max: float, dt: float) -> float:
    """Bytes of the delay history buffer for internal step dt [s]: its rows (history_rows, what
    fmus/plant/buffer.py allocates) of n_unknowns doubles, plus their times; inf when τ_max/dt
    overflows."""
    return 8.0 * history_rows(tau_max, dt) * (n_unknowns + 1)  # may be inf
