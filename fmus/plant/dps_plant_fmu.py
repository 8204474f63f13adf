"""The plant FMU: FMI glue around fmus.plant.core (no numerics here).

The class line must read `(Fmi2Slave)`: pythonfmu's loader finds the model class with that
regular expression. `Fmi2Slave` is therefore the project's guarded base class under that name.
"""

from __future__ import annotations

# First: in a C host this puts the build's site-packages (numpy, scipy) on sys.path.
import fmus.common.environment  # noqa: F401

# isort: split

from pathlib import Path
from typing import Any

import numpy as np

from fmus.common.paper import paper_positions
from fmus.common.slave import GuardedSlave as Fmi2Slave
from fmus.plant.core import PlantCore, PlantOutputs
from fmus.plant.params import PLANT_PARAMETERS, plant_config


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
        self.u_rate = np.zeros(self.n)
        self.state_arrays = ("theta", "theta_dot", "u", "u_rate")

        for spec in PLANT_PARAMETERS:
            self.parameter(spec.name, spec.default, spec.description, spec.unit)

        self.array_input(
            "theta", self.theta, "position theta_i [m]", self._mark_positions, unit="m"
        )
        self.array_input(
            "theta_dot",
            self.theta_dot,
            "velocity theta_i' [m/s] over the step",
            lambda: None,
            unit="m/s",
        )
        self.array_input("u", self.u, "actuator signal u_i", lambda: None, self.u_rate)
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
    def make_core(self) -> PlantCore:
        config = plant_config(self.params, self.n, self.k_points, Path(self.resources or "."))
        return PlantCore(config, self.start_time)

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
        warnings = self.core.step(t, h, self.theta, self.theta_dot, self.u, self.u_rate)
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
