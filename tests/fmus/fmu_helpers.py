"""Helpers for driving a built FMU through orchestrator.fmu.slave in the tests."""

from __future__ import annotations

import xml.etree.ElementTree as ET
import zipfile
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


def record(fmu: FmuInstance, ks: range, h: float, names) -> list[list[float]]:
    """Step k = ks (each by h) and the values of names after each step."""
    out = []
    for k in ks:
        step(fmu, k, h)
        out.append(fmu.get(names))
    return out


def interface(path) -> tuple[ET.Element, list[str], dict[str, str], dict[str, list[str]]]:
    """An FMU's modelDescription: its root, the variables' names in order, each one's causality,
    and each output's dependencies by name."""
    with zipfile.ZipFile(path) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    variables = root.find("ModelVariables").findall("ScalarVariable")
    names = [v.get("name") for v in variables]
    causality = {v.get("name"): v.get("causality") for v in variables}
    deps = {
        names[int(u.get("index")) - 1]: [names[int(d) - 1] for d in u.get("dependencies").split()]
        for u in root.find("ModelStructure").find("Outputs")
    }
    return root, names, causality, deps


def per_agent(n_agents: int = 2, **names: tuple[str, ...]) -> dict[str, str]:
    """The causality expected of each agent's variables: per_agent(input=("y",)) gives
    {"y[1]": "input", "y[2]": "input"} for two agents."""
    return {
        f"{n}[{i}]": causality
        for causality, ns in names.items()
        for n in ns
        for i in range(1, n_agents + 1)
    }
