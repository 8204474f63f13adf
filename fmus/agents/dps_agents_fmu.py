"""The agents FMU: FMI glue around fmus.agents.core (no numerics here).

The class line must read `(Fmi2Slave)`: pythonfmu's loader finds the model class with that
regular expression. `Fmi2Slave` is therefore the project's guarded base class under that name.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from fmus.agents.config import AgentsConfig, paper_gamma
from fmus.agents.core import AgentsCore, AgentsOutputs
from fmus.common.paper import paper_positions
from fmus.common.slave import GuardedSlave as Fmi2Slave

_DEFAULT = AgentsConfig()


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
        self.state_arrays = ("y", "w_minus", "w_plus")

        p = self.parameter
        p(
            "law",
            _DEFAULT.law,
            "guidance law: 'theorem1', 'theorem1_as_printed', 'corollary1', "
            "'corollary1_as_printed', 'fixed', 'off'",
        )
        p("p", _DEFAULT.p, "guidance gain p, > 0")
        p("eps", _DEFAULT.eps, "box half-width eps [m]; must equal the plant's")
        p("l", _DEFAULT.l, "domain length l [m]; agents stay in [eps, l - eps]")
        p("R", _DEFAULT.R, "neighbour radius R [m], > 0 (INF: everyone is a neighbour)")
        p("v_max", _DEFAULT.v_max, "speed limit [m/s], > 0 (INF: none)")
        p("f_max", _DEFAULT.f_max, "force limit [N], > 0 (INF: none)")
        p("dt_max", _DEFAULT.dt_max, "largest RK4 substep [s], > 0")
        gamma = paper_gamma(n)
        theta0 = paper_positions(n)
        for i in range(n):
            a = i + 1
            p(f"m[{a}]", _DEFAULT.m[0], f"mass m_{a} [kg], > 0")
            p(f"k[{a}]", _DEFAULT.k[0], f"spring k_{a} [N/m], >= 0")
            p(f"d[{a}]", _DEFAULT.d[0], f"damping d_{a} [N s/m], >= 0")
            p(f"r[{a}]", _DEFAULT.r[0], f"non-interacting gain r_{a} (corollary laws), > 0")
            p(f"theta0[{a}]", theta0[i], f"initial position of agent {a} [m], in [eps, l - eps]")
            p(f"theta_dot0[{a}]", 0.0, f"initial velocity of agent {a} [m/s]")
        for i in range(n):
            for j in range(n):
                p(
                    f"Gamma[{i + 1},{j + 1}]",
                    gamma[i][j],
                    f"feedback gain r_{i + 1}{j + 1}; Gamma symmetric positive definite",
                )

        self.array_input("y", self.y, "sensor reading y_i (from the plant)", self._invalidate)
        self.array_input(
            "w_minus", self.w_minus, "w(t, theta_i - eps) (from the plant)", self._invalidate
        )
        self.array_input(
            "w_plus", self.w_plus, "w(t, theta_i + eps) (from the plant)", self._invalidate
        )
        all_y = [f"y[{j + 1}]" for j in range(n)]
        for i in range(n):
            a = i + 1
            self.output(
                f"theta[{a}]", lambda i=i: self._o().theta[i], f"position theta_{a} [m]", []
            )
            self.output(
                f"theta_dot[{a}]",
                lambda i=i: self._o().theta_dot[i],
                f"velocity theta_{a}' [m/s]",
                [],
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
            )

    # -- parameters → validated config ------------------------------------------------------
    def config(self) -> AgentsConfig:
        """Build the core's validated configuration from the FMU parameters."""
        q, n = self.params, self.n

        def per_agent(name: str) -> tuple[float, ...]:
            return tuple(q[f"{name}[{i + 1}]"] for i in range(n))

        return AgentsConfig(
            n_agents=n,
            law=q["law"],
            p=q["p"],
            m=per_agent("m"),
            k=per_agent("k"),
            d=per_agent("d"),
            eps=q["eps"],
            l=q["l"],
            R=q["R"],
            gamma=tuple(tuple(q[f"Gamma[{i + 1},{j + 1}]"] for j in range(n)) for i in range(n)),
            r=per_agent("r"),
            theta0=per_agent("theta0"),
            theta_dot0=per_agent("theta_dot0"),
            v_max=q["v_max"],
            f_max=q["f_max"],
            dt_max=q["dt_max"],
        )

    def make_core(self) -> AgentsCore:
        return AgentsCore(self.config())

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
        for msg in self.core.step(h, self.y, self.w_minus, self.w_plus):
            self.warn(f"{self.instance_name}: {msg}")
        self._out = None
        return True

    def after_restore(self, meta: dict[str, Any]) -> None:
        self._out = None
