"""The agents FMU's model: its variable table and the runtime around fmus.agents.core.

Size: n agents, fixed at build time.
"""

from __future__ import annotations

from typing import Any, ClassVar

from fmus.agents.core import AgentsCore, AgentsOutputs, fastest_vehicle, interval_count
from fmus.agents.params import AGENTS_PARAMETERS, agents_config
from fmus.common.errors import all_finite
from fmus.common.model import Dep, Model, Var, params
from fmus.common.steps import step_count

_AGENT = ("n",)
_FIELD = (Dep("y", "all"), Dep("w_minus"), Dep("w_plus"))
#: the inputs, in the table's order (consecutive in the store: `Model.rows`)
_INPUTS = ("y", "w_minus", "w_plus")

VARIABLES: tuple[Var, ...] = (
    *params(AGENTS_PARAMETERS),
    Var(
        "y", "input", "sensor reading y_i (from the plant) (agent {i})", shape=_AGENT,
        derivative=True, doc="sensor reading yi (from the plant)", doc_unit="m·[w]",
    ),
    Var(
        "w_minus", "input", "w(t, theta_i - eps) (from the plant) (agent {i})", shape=_AGENT,
        derivative=True, doc="w(t, θi − ε) (from the plant)", doc_unit="[w]",
    ),
    Var(
        "w_plus", "input", "w(t, theta_i + eps) (from the plant) (agent {i})", shape=_AGENT,
        derivative=True, doc="w(t, θi + ε) (from the plant)", doc_unit="[w]",
    ),
    Var("theta", "output", "position theta_{i} [m]", "m", shape=_AGENT, doc="position θi"),
    Var(
        "theta_dot", "output", "velocity theta_{i}' [m/s]", "m/s", shape=_AGENT,
        doc="velocity θi'",
    ),
    Var(
        "u", "output", "actuator signal u_{i} = -sum_(j in N_{i}) r_{i}j y_j", shape=_AGENT,
        depends=(Dep("y", "all"),), doc="actuator signal ui = −Σ_{j∈N_i} r_ij yj",
    ),
    Var(
        "f", "output", "guidance force f_{i} [N]", "N", shape=_AGENT, depends=_FIELD,
        doc="guidance force fi",
    ),
)  # fmt: skip


class AgentsModel(Model):
    """Mobile actuator–sensor network: m θ'' = f by the guidance law, u = −Γ y over N_i."""

    kind = "agents"
    summary = (
        "n vehicles m_i theta_i'' = f_i (guidance law) with output feedback "
        "u = -Gamma y over the neighbour graph (Jiang, Cui & Lou, IFAC 2014)"
    )
    variables: ClassVar[tuple[Var, ...]] = VARIABLES
    feedthrough = frozenset({"y", "w_minus", "w_plus"})

    def make_core(self) -> AgentsCore:
        return AgentsCore(agents_config(self.parameters(), self.sizes["n"]))

    def _inputs(self) -> tuple[Any, Any, Any]:
        return self.block("y"), self.block("w_minus"), self.block("w_plus")

    def _input_rates(self) -> tuple[Any, Any, Any]:
        return self.rate_block("y"), self.rate_block("w_minus"), self.rate_block("w_plus")

    def _finite(self, rates: bool = False) -> bool:
        """The inputs (their derivatives with `rates`) are all finite: one check of the block
        that holds them. The core then takes them as checked; else it names the culprit."""
        return all_finite(self.rows(_INPUTS, rates))

    def compute_outputs(self) -> AgentsOutputs:
        # fields named as the outputs
        return self.ensure_core().outputs(*self._inputs(), checked=self._finite())

    def internal_steps(self, h: float) -> float:
        """The check intervals of advance(): ⌈h/dt_max⌉, or more where a stiff vehicle needs
        shorter ones (agents.core.interval_count: the same count)."""
        if self.core is not None:
            return interval_count(self.core.cfg, h)
        return step_count(h / float(self.block("dt_max")))

    def internal_step_rule(self, h: float) -> str:
        dt_max = float(self.block("dt_max"))
        text = f"of at most dt_max = {dt_max:g} s"
        if self.core is not None and self.core.cfg.guidance.moves:
            rate, i = fastest_vehicle(self.core.cfg)
            if h * rate > h / dt_max:
                k = i + 1
                text = (
                    f"of at most 1/{rate:g} s, set by the fastest vehicle's rate "
                    f"(k[{k}] + d[{k}])/m[{k}] = {rate:g} 1/s (and of at most dt_max = "
                    f"{dt_max:g} s)"
                )
        return text

    def advance(self, t: float, h: float) -> None:
        checked = self._finite() and self._finite(rates=True)
        self.warnings.extend(
            self.core.step(h, *self._inputs(), self._input_rates(), checked=checked)
        )
