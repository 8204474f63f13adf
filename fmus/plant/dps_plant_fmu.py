"""The plant FMU: FMI glue around fmus.plant.core (no numerics here).

The class line must read `(Fmi2Slave)`: pythonfmu's loader finds the model class with that
regular expression. `Fmi2Slave` is therefore the project's guarded base class under that name.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from fmus.common.errors import ConfigError, require_one_of
from fmus.common.paper import paper_positions
from fmus.common.slave import GuardedSlave as Fmi2Slave
from fmus.plant.config import PlantConfig
from fmus.plant.core import PlantCore, PlantOutputs
from fmus.plant.delay import DELAY_KINDS, ConstantDelay, SineDelay, TableDelay, parse_table
from fmus.plant.history import (
    HISTORY_KINDS,
    ModeHistory,
    PaperHistory,
    ZeroHistory,
    load_history_table,
)

_DEFAULT = PlantConfig()


class DpsPlant(Fmi2Slave):
    """Delayed 1-D reaction–diffusion plant with n moving box actuators/sensors."""

    author = "dps-cosim"
    description = (
        "w_t = a1 w_xx + a2 w + a3 w(t - tau(t)) + sum_i b(x; theta_i) u_i on [0, l], "
        "Dirichlet ends (Jiang, Cui & Lou, IFAC 2014)"
    )

    def __init__(
        self,
        instance_name: str,
        resources: str | None = None,
        visible: bool = False,
        logger: object = None,
    ) -> None:
        super().__init__(instance_name, resources, visible, logger)
        info = self.build_info()
        self.n = int(info["n"])
        self.k_points = int(info["K"])
        self.params: dict[str, Any] = {}
        self.core: PlantCore | None = None
        self._out: PlantOutputs | None = None
        self._positions_stale = True
        self.theta = np.array(paper_positions(self.n))
        self.theta_dot = np.zeros(self.n)
        self.u = np.zeros(self.n)
        self.state_arrays = ("theta", "theta_dot", "u")

        p = self.parameter
        p("l", _DEFAULT.l, "domain length l [m], > 0")
        p("a1", _DEFAULT.a1, "diffusion coefficient a1 [m2/s], > 0")
        p("a2", _DEFAULT.a2, "reaction coefficient a2 [1/s]")
        p("a3", _DEFAULT.a3, "delayed reaction coefficient a3 [1/s]")
        p("eps", _DEFAULT.eps, "box half-width eps [m], 0 < 2 eps < l")
        p(
            "delay_profile",
            "constant",
            "tau(t): 'constant' (tau), 'sine' (tau + tau_amp sin(tau_omega t + tau_phase)), 'table' (tau_table)",
        )
        p("tau", 2.0, "delay tau [s] (the mean tau0 for 'sine'), >= 0")
        p("tau_amp", 0.0, "sine delay amplitude [s], |tau_amp| <= tau")
        p("tau_omega", 1.0, "sine delay angular frequency [rad/s], |tau_amp tau_omega| < 1")
        p("tau_phase", 0.0, "sine delay phase [rad]")
        p("tau_table", "0:2", "table delay 't:tau, t:tau, ...' [s:s], tau >= 0, slopes < 1")
        p("history", "paper", "phi(t,x) on [-tau_max, 0]: 'paper', 'zero', 'mode', 'table'")
        p("history_amp", 1.0, "mode history amplitude A")
        p("history_lambda", 0.0, "mode history rate lambda [1/s]: A e^(lambda t) sin(k pi x/l)")
        p("history_k", 1, "mode history mode number k >= 1")
        p(
            "history_table",
            "",
            "CSV file 't, x1, x2, ...' for the 'table' history (relative to resources)",
        )
        p("n_cells", _DEFAULT.n_cells, "number of uniform cells, >= l/eps")
        p("dt_max", _DEFAULT.dt_max, "largest internal time step [s], > 0")
        p(
            "sensor",
            _DEFAULT.sensor,
            "y_i: 'exact' box integral or 'two_point' eps (w(th-eps)+w(th+eps))",
        )

        self.array_input("theta", self.theta, "position theta_i [m]", self._mark_positions)
        self.array_input(
            "theta_dot", self.theta_dot, "velocity theta_i' [m/s] over the step", lambda: None
        )
        self.array_input("u", self.u, "actuator signal u_i", lambda: None)
        for i in range(self.n):
            th = [f"theta[{i + 1}]"]
            self.output(
                f"y[{i + 1}]",
                lambda i=i: self._o().y[i],
                f"sensor reading y_{i + 1} = int c(x; theta) w dx",
                th,
            )
            self.output(
                f"w_minus[{i + 1}]",
                lambda i=i: self._o().w_minus[i],
                f"w(t, theta_{i + 1} - eps)",
                th,
            )
            self.output(
                f"w_plus[{i + 1}]",
                lambda i=i: self._o().w_plus[i],
                f"w(t, theta_{i + 1} + eps)",
                th,
            )
        self.output("w_norm", lambda: self._o().w_norm, "L2 norm of w(t, .) over [0, l]", [])
        for k in range(self.k_points):
            self.output(
                f"w_profile[{k + 1}]",
                lambda k=k: self._o().w_profile[k],
                f"w(t, x_{k + 1}), x_k = k l/(K+1)",
                [],
            )

    # -- parameters → validated config ------------------------------------------------------
    def config(self) -> PlantConfig:
        """Build the core's validated configuration from the FMU parameters."""
        q = self.params
        kind = require_one_of("delay_profile", q["delay_profile"], DELAY_KINDS)
        if kind == "constant":
            delay = ConstantDelay(q["tau"])
        elif kind == "sine":
            delay = SineDelay(q["tau"], q["tau_amp"], q["tau_omega"], q["tau_phase"])
        else:
            delay = TableDelay(*parse_table("tau_table", q["tau_table"]))
        hist = require_one_of("history", q["history"], HISTORY_KINDS)
        if hist == "paper":
            history = PaperHistory()
        elif hist == "zero":
            history = ZeroHistory()
        elif hist == "mode":
            history = ModeHistory(q["history_amp"], q["history_lambda"], q["history_k"])
        else:
            if not q["history_table"]:
                raise ConfigError("history_table", "is empty but history = 'table'")
            history = load_history_table(self._resource_path(q["history_table"]))
        return PlantConfig(
            n_agents=self.n,
            l=q["l"],
            a1=q["a1"],
            a2=q["a2"],
            a3=q["a3"],
            eps=q["eps"],
            delay=delay,
            history=history,
            n_cells=q["n_cells"],
            dt_max=q["dt_max"],
            sensor=q["sensor"],
            n_profile=self.k_points,
        )

    def make_core(self) -> PlantCore:
        return PlantCore(self.config(), self.start_time)

    def _resource_path(self, name: str) -> str:
        p = Path(name)
        return str(p if p.is_absolute() else Path(self.resources or ".") / p)

    def on_parameter_change(self) -> None:
        self.core = None
        self._out = None

    def _mark_positions(self) -> None:
        self._positions_stale = True
        self._out = None

    # -- outputs: refreshed once per step, or when θ changes --------------------------------------
    def _o(self) -> PlantOutputs:
        if self._out is None:
            if self.core is None:
                self.core = self.make_core()
                self._positions_stale = True
            if self._positions_stale:
                for msg in self.core.set_positions(self.theta):
                    self.warn(f"{self.instance_name}: {msg}")
                self._positions_stale = False
            self._out = self.core.outputs()
        return self._out

    # -- FMI life cycle ---------------------------------------------------------------------------
    def model_initialize(self) -> None:
        self.core = None
        self._out = None
        self._o()

    def model_step(self, t: float, h: float) -> bool:
        warnings = self.core.step(t, h, self.theta, self.theta_dot, self.u)
        for msg in warnings:
            self.warn(f"{self.instance_name}: {msg}")
        self._positions_stale = False
        self._out = self.core.outputs()
        return True

    def extra_state(self) -> dict[str, Any]:
        return {"positions_stale": self._positions_stale}

    def after_restore(self, meta: dict[str, Any]) -> None:
        self._positions_stale = bool(meta["positions_stale"])
        self._out = None
