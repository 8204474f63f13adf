"""The agents FMU: FMI glue around fmus.agents.core (no numerics here).

The class line must read `(Fmi2Slave)`: pythonfmu's loader finds the model class with that
regular expression. `Fmi2Slave` is therefore the project's guarded base class under that name.
"""

from __future__ import annotations

# First: in a C host this puts the build's site-packages (numpy, scipy) on sys.path.
import fmus.common.environment  # noqa: F401

# isort: split

from typing import Any

import numpy as np

from fmus.agents.core import AgentsCore, AgentsOutputs
from fmus.agents.params import agents_config, agents_parameters
from fmus.common.slave import GuardedSlave as Fmi2Slave


class DpsAgents(Fmi2Slave):
    """Mobile actuator–sensor network: m θ'' = f by the guidance law, u = −Γ y over N_i."""

    author = "dps-cosim"
    description = (
        "n vehicles m_i theta_i'' = f_i (guidance law) with output feedback "
        "u = -Gamma y over the neighbour graph (Jiang, Cui & Lou, IFAC 2014)"
    )

    def __init__(
        self,
        instance_name: str,
        resources: str | None = None,
        visible: bool = False,
        logger: object = None,
    ) -> None:
        super().__init__(instance_name, resources, visible, logger)
        self.n = n = int(self.build_info()["n"])
        self.params: dict[str, Any] = {}
        self.core: AgentsCore | None = None
        self._out: AgentsOutputs | None = None
        self.y = np.zeros(n)
        self.w_minus = np.zeros(n)
        self.w_plus = np.zeros(n)
        self.y_rate = np.zeros(n)
        self.w_minus_rate = np.zeros(n)
        self.w_plus_rate = np.zeros(n)
        self.state_arrays = ("y", "w_minus", "w_plus", "y_rate", "w_minus_rate", "w_plus_rate")

        for spec in agents_parameters(n):
            self.parameter(spec.name, spec.default, spec.description, spec.unit)

        self.array_input(
            "y", self.y, "sensor reading y_i (from the plant)", self._invalidate, self.y_rate
        )
        self.array_input(
            "w_minus",
            self.w_minus,
            "w(t, theta_i - eps) (from the plant)",
            self._invalidate,
            self.w_minus_rate,
        )
        self.array_input(
            "w_plus",
            self.w_plus,
            "w(t, theta_i + eps) (from the plant)",
            self._invalidate,
            self.w_plus_rate,
        )
        all_y = [f"y[{j + 1}]" for j in range(n)]
        for i in range(n):
            a = i + 1
            self.output(
                f"theta[{a}]", lambda i=i: self._o().theta[i], f"position theta_{a} [m]", [], "m"
            )
            self.output(
                f"theta_dot[{a}]",
                lambda i=i: self._o().theta_dot[i],
                f"velocity theta_{a}' [m/s]",
                [],
                "m/s",
            )
            self.output(
                f"u[{a}]",
                lambda i=i: self._o().u[i],
                f"actuator signal u_{a} = -sum_(j in N_{a}) r_{a}j y_j",
                all_y,
            )
            self.output(
                f"f[{a}]",
                lambda i=i: self._o().f[i],
                f"guidance force f_{a} [N]",
                [*all_y, f"w_minus[{a}]", f"w_plus[{a}]"],
                "N",
            )

    # -- parameters → validated config ------------------------------------------------------
    def make_core(self) -> AgentsCore:
        return AgentsCore(agents_config(self.params, self.n))

    def on_parameter_change(self) -> None:
        self.core = None
        self._out = None

    def _invalidate(self) -> None:
        self._out = None

    # -- outputs: from the state and the current inputs (u and f feed through) ----------------------
    def _o(self) -> AgentsOutputs:
        if self._out is None:
            if self.core is None:
                self.core = self.make_core()
            self._out = self.core.outputs(self.y, self.w_minus, self.w_plus)
        return self._out

    # -- FMI life cycle -----------------------------------------------------------------------------
    def model_initialize(self) -> None:
        self.core = None
        self._out = None
        self._o()

    def model_step(self, t: float, h: float) -> bool:
        rates = (self.y_rate, self.w_minus_rate, self.w_plus_rate)
        for msg in self.core.step(h, self.y, self.w_minus, self.w_plus, rates):
            self.warn(f"{self.instance_name}: {msg}")
        self._out = None
        return True

    def after_restore(self, meta: dict[str, Any]) -> None:
        self._out = None
