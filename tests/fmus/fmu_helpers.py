"""Helpers for driving a built FMU through orchestrator.fmi in the tests."""

from __future__ import annotations

from orchestrator.fmi import FmuInstance


def start(path, params=None, inputs=None, name="fmu") -> FmuInstance:
    """Instantiate, set parameters and inputs, and initialise at t = 0."""
    fmu = FmuInstance(path, name)
    fmu.call("fmi2SetupExperiment", lambda: fmu.slave.setupExperiment(startTime=0.0))
    fmu.call("fmi2EnterInitializationMode", fmu.slave.enterInitializationMode)
    fmu.set(params or {})
    fmu.set(inputs or {})
    fmu.call("fmi2ExitInitializationMode", fmu.slave.exitInitializationMode)
    return fmu


def step(fmu: FmuInstance, k: int, h: float) -> None:
    fmu.call("fmi2DoStep", lambda: fmu.slave.doStep(k * h, h))
