"""Helpers for driving a built FMU through orchestrator.fmu.slave in the tests."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from orchestrator.fmu.slave import FmuSlave

if TYPE_CHECKING:
    from collections.abc import Mapping


class FmuInstance(FmuSlave):
    """The tests' view of an FMU: values by name as lists and dicts, as a user types them."""

    def __init__(self, path, name: str = "fmu") -> None:
        super().__init__(path, name)

    def get(self, names) -> list[float]:  # type: ignore[override]
        return super().get(tuple(names)).tolist()

    def set(self, values: Mapping[str, Any]) -> None:  # type: ignore[override]
        self.set_values(values)


def start(path, params=None, inputs=None, name="fmu", start_time=0.0) -> FmuInstance:
    """Instantiate, set parameters and inputs, and initialise at start_time (default 0)."""
    fmu = FmuInstance(path, name)
    fmu.call("fmi2SetupExperiment", lambda: fmu.slave.setupExperiment(startTime=start_time))
    fmu.call("fmi2EnterInitializationMode", fmu.slave.enterInitializationMode)
    fmu.set(params or {})
    fmu.set(inputs or {})
    fmu.call("fmi2ExitInitializationMode", fmu.slave.exitInitializationMode)
    return fmu


def step(fmu: FmuInstance, k: int, h: float) -> None:
    fmu.call("fmi2DoStep", lambda: fmu.slave.doStep(k * h, h))
