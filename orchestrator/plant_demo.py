"""Simulate the plant FMU alone: the paper's history, u = 0, agents held at θ0."""

from __future__ import annotations

from pathlib import Path

from orchestrator.fmi import FmuInstance


def run_plant_alone(
    fmu_path: Path, stop_time: float = 20.0, step: float = 0.01, report_every: float = 5.0
) -> list[tuple[float, float]]:
    """(t, ‖w(t)‖) at multiples of `report_every`, from a master loop on fmpy's FMU2Slave."""
    n_steps = round(stop_time / step)
    every = round(report_every / step)
    fmu = FmuInstance(fmu_path, "plant")
    rows: list[tuple[float, float]] = []
    try:
        fmu.call("fmi2SetupExperiment", lambda: fmu.slave.setupExperiment(startTime=0.0))
        fmu.call("fmi2EnterInitializationMode", fmu.slave.enterInitializationMode)
        fmu.call("fmi2ExitInitializationMode", fmu.slave.exitInitializationMode)
        for k in range(n_steps + 1):
            if k % every == 0:
                rows.append((k * step, fmu.get(["w_norm"])[0]))
            if k < n_steps:
                fmu.call("fmi2DoStep", lambda k=k: fmu.slave.doStep(k * step, step))
        fmu.call("fmi2Terminate", fmu.slave.terminate)
    finally:
        fmu.free()
    return rows
