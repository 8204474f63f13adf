"""The plant FMU's model: its variable table and the runtime around fmus.plant.core.

Sizes: n agents (boxes) and K profile points, fixed at build time.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from fmus.common.errors import ConfigError, InputError
from fmus.common.model import Dep, Model, Var, params
from fmus.common.paper import paper_positions
from fmus.common.steps import step_count
from fmus.plant.config import PlantConfig, history_nbytes
from fmus.plant.core import PlantCore, PlantOutputs
from fmus.plant.history import TableHistory
from fmus.plant.params import PLANT_PARAMETERS, plant_config
from fmus.plant.space import step_weight

if TYPE_CHECKING:
    from collections.abc import Iterable, Mapping

_AGENT = ("n",)

VARIABLES: tuple[Var, ...] = (
    *params(PLANT_PARAMETERS),
    Var(
        "theta", "input", "position theta_i [m] (agent {i})", "m", shape=_AGENT,
        start=lambda sizes: paper_positions(sizes["n"]),
        doc="position θi of agent i, in [0, l] (outside: the part of the box inside acts; "
        "warned once)",
    ),
    Var(
        "theta_dot", "input", "velocity theta_i' [m/s] over the step (agent {i})", "m/s",
        shape=_AGENT,
        doc="θi' at the start of the step; inside it the box moves as θi + θi'·s (0 holds it)",
    ),
    Var(
        "u", "input", "actuator signal u_i (agent {i})", shape=_AGENT, derivative=True,
        doc="actuator signal ui, held over the step (or ramped with its input derivative)",
    ),
    Var(
        "y", "output", "sensor reading y_{i} = int c(x; theta) w dx", shape=_AGENT,
        depends=(Dep("theta"),), doc="sensor reading yi = ∫ b(x; θi) w dx", doc_unit="m·[w]",
    ),
    Var(
        "w_minus", "output", "w(t, theta_{i} - eps)", shape=_AGENT, depends=(Dep("theta"),),
        doc="w(t, θi − ε)", doc_unit="[w]",
    ),
    Var(
        "w_plus", "output", "w(t, theta_{i} + eps)", shape=_AGENT, depends=(Dep("theta"),),
        doc="w(t, θi + ε)", doc_unit="[w]",
    ),
    Var(
        "w_norm", "output", "L2 norm of w(t, .) over [0, l]", doc="‖w(t, ·)‖ in L2(0, l)",
        doc_unit="[w]·m^½",
    ),
    Var(
        "w_profile", "output", "w(t, x_{i}), x_k = k l/(K+1)", shape=("K",),
        doc="w(t, xk), xk = k·l/(K+1), k = 1..K", doc_unit="[w]",
    ),
)  # fmt: skip


class PlantModel(Model):
    """Delayed 1-D reaction–diffusion plant with n moving box actuators/sensors."""

    kind = "plant"
    summary = (
        "w_t = a1 w_xx + a2 w + a3 w(t - tau(t)) + sum_i b(x; theta_i) u_i on [0, l], "
        "Dirichlet ends (Jiang, Cui & Lou, IFAC 2014)"
    )
    variables: ClassVar[tuple[Var, ...]] = VARIABLES
    feedthrough = frozenset({"theta"})

    def __init__(self, sizes: Mapping[str, int], resources: Any = None) -> None:
        super().__init__(sizes, resources)
        self._positions_stale = True

    # -- parameters → validated config → core --------------------------------------------------
    def make_core(self) -> PlantCore:
        config = plant_config(self.parameters(), self.sizes["n"], self.sizes["K"], self.resources)
        self._check_history(config.history_nbytes, config, config.dt_max)
        try:
            return PlantCore(config, self.start_time)
        except MemoryError:
            raise self._unallocated(config.history_nbytes, config, config.dt_max) from None

    def _check_history(self, need: float, config: PlantConfig, dt: float) -> None:
        """ConfigError when the delay history would need more than max_history_mib, or more
        than any array can hold (2^63 bytes, whatever the limit)."""
        limit = float(self.block("max_history_mib"))
        if need > limit * 2**20:
            raise ConfigError(
                "max_history_mib",
                f"the delay history would need {need / 2**20:.4g} MiB (n_cells = "
                f"{config.n_cells}, τ_max = {config.delay.tau_max:g} s, internal step "
                f"{dt:g} s), more than max_history_mib = {limit:g}",
            )
        if need >= 2.0**63:
            raise self._unallocated(need, config, dt)

    def _unallocated(self, need: float, config: PlantConfig, dt: float) -> ConfigError:
        """The error for a delay history within max_history_mib that the process could not
        allocate (a limit raised beyond the machine's memory)."""
        return ConfigError(
            "max_history_mib",
            f"the delay history of {need / 2**20:.4g} MiB (n_cells = {config.n_cells}, τ_max = "
            f"{config.delay.tau_max:g} s, internal step {dt:g} s) could not be allocated: it is "
            f"within max_history_mib = {float(self.block('max_history_mib')):g}, but more than "
            "this process can have; lower the limit, or use fewer cells or a longer dt_max",
        )

    def internal_steps(self, h: float) -> float:
        return step_count(h / float(self.block("dt_max")))

    def check_step_limits(self, h: float) -> None:
        super().check_step_limits(h)
        # An internal step costs in proportion to the cells (a million cells make each one
        # about 0.2 s), and more where 2·n_cells makes a slow FFT length (up to 13 times), so
        # max_internal_steps alone does not bound a call.
        m, cells = self.internal_steps(h), int(self.block("n_cells"))
        weight, prime = step_weight(cells)
        limit = float(self.block("max_cell_steps"))
        if m * cells * weight > limit:
            slow = (
                f" counted {weight:.3g} times (2·n_cells = {2 * cells} has the prime factor "
                f"{prime}, a slow length for the transforms)"
                if weight > 1.0
                else ""
            )
            raise InputError(
                "communicationStepSize",
                f"= {h:g} s needs {m:.4g} internal steps {self.internal_step_rule(h)} of "
                f"n_cells = {cells} cells each{slow}, {m * cells * weight:.4g} cell steps, more "
                f"than max_cell_steps = {limit:g}: take smaller steps, use fewer cells"
                f"{' or a size with small factors' if weight > 1.0 else ''} or raise the limit",
            )
        # A step shorter than dt_max refines the history's rows: within the limit too.
        cfg = self.core.cfg if self.core is not None else None
        dt = h / m
        if cfg is not None and dt < cfg.dt_max:
            self._check_history(history_nbytes(cfg.n_unknowns, cfg.delay.tau_max, dt), cfg, dt)

    def core_built(self) -> None:
        self._positions_stale = True

    def inputs_changed(self, bases: frozenset[str]) -> None:
        if "theta" in bases:
            self._positions_stale = True

    # -- outputs: at the boxes' current positions -------------------------------------------------
    def compute_outputs(self) -> PlantOutputs:
        core = self.ensure_core()
        if self._positions_stale:
            self.warnings.extend(core.set_positions(self.block("theta")))
            self._positions_stale = False
        return core.outputs()  # a NamedTuple whose fields are named as the outputs

    def advance(self, t: float, h: float) -> None:
        try:
            warnings = self.core.step(
                t,
                h,
                self.block("theta"),
                self.block("theta_dot"),
                self.block("u"),
                self.rate_block("u"),
            )
        except MemoryError:
            cfg = self.core.cfg
            dt = h / self.internal_steps(h)
            need = history_nbytes(cfg.n_unknowns, cfg.delay.tau_max, min(dt, cfg.dt_max))
            raise self._unallocated(need, cfg, min(dt, cfg.dt_max)) from None
        self.warnings.extend(warnings)
        # After the step the boxes are at θ + θ'·h until the master sets new positions.
        self._positions_stale = False

    def overflow_suspects(self) -> Iterable[tuple[str, float, float]]:
        # A table history's values are not a Real parameter, but they can overflow the field.
        history = self.core.cfg.history if self.core is not None else None
        if isinstance(history, TableHistory):
            yield "history_table", float(np.max(np.abs(np.asarray(history.values)))), 1.0

    def extra_state(self) -> dict[str, Any]:
        return {"positions_stale": self._positions_stale}

    def after_restore(self, meta: Mapping[str, Any]) -> None:
        self._positions_stale = bool(meta["positions_stale"])
        if self.core is not None and meta.get("initialized"):
            t, core_t = float(meta["time"]), self.core.t
            if abs(t - core_t) > 1e-9 * max(1.0, abs(t)):
                raise InputError(
                    "state",
                    f"is not a state of this model: its time {t!r} is not that of its field "
                    f"({core_t!r})",
                )
