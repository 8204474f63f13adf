"""What the fuzzer knows about each FMU, as plain JSON for the workers.

The variables come from the FMU's own modelDescription; each parameter's bounds and each
input's acceptance of a derivative from the model's variable table (`fmus.<model>.model`), the
one place they are declared. Only the supervisor imports this module: a worker that imported
`fmus` would make the FMUs run the project's modules instead of the copies they carry.

Added here, because no table says them: the inputs' nominal ranges (values a master would
send), the parameters whose rules tie them together (a refusal of one may name another), and a
few valid variations of the defaults that reach other code paths (for the state round trips).
"""

from __future__ import annotations

import importlib
import math
from typing import TYPE_CHECKING, Any

from fmpy import read_model_description

from fmus.common import names
from orchestrator.fmu.build import MODELS

if TYPE_CHECKING:
    from pathlib import Path

#: Nominal ranges of the inputs by base name: what a master sends in the paper's case.
NOMINAL: dict[str, dict[str, tuple[float, float]]] = {
    "plant": {"theta": (0.1, 0.9), "theta_dot": (-0.3, 0.3), "u": (-2.0, 2.0)},
    "agents": {"y": (-0.05, 0.05), "w_minus": (-0.7, 0.7), "w_plus": (-0.7, 0.7)},
}

#: Parameters whose rules involve each other: a refusal of one may name any of its group.
GROUPS: dict[str, list[list[str]]] = {
    "plant": [
        ["l", "eps", "n_cells"],  # 2ε < l, n_cells ≥ l/ε
        ["tau", "tau_amp", "tau_omega", "max_history_mib"],  # |A| ≤ τ0, |Aω| < 1, memory
        ["tau_table", "max_history_mib", "history_table"],  # slopes, memory, coverage
        ["dt_max", "n_cells", "max_history_mib", "max_internal_steps", "max_cell_steps"],
        ["history", "history_code", "history_table"],
        ["delay_profile", "delay_profile_code"],
        ["sensor", "sensor_code"],
    ],
    "agents": [
        ["eps", "l", "theta0"],  # 2ε < l, θ0 in [ε, l − ε]
        ["Gamma"],  # symmetric positive definite
        ["dt_max", "max_internal_steps"],
        ["law", "law_code"],
    ],
}

#: Valid variations of the defaults (one value per listed parameter is drawn) for the trials
#: that need a working instance: other delay forms, histories, sensors, laws and limits.
VARIANTS: dict[str, dict[str, list[Any]]] = {
    "plant": {
        "delay_profile": ["constant", "constant", "sine", "table"],
        "tau": [2.0, 0.5, 0.005, 0.0],
        "tau_amp": [0.0, 0.001],
        "tau_omega": [1.0, 3.0],
        "tau_table": ["0:2", "0:0.5, 1:0.9, 3:0.2", "-1:0.004, 2:0.004"],
        "history": ["paper", "zero", "mode"],
        "history_lambda": [0.0, -0.5],
        "sensor": ["exact", "two_point"],
        "n_cells": [1200, 200, 4001],
        "dt_max": [0.01, 0.004],
        "a3": [0.01, 0.0, -0.5],
    },
    "agents": {
        "law": [
            "theorem1",
            "theorem1_as_printed",
            "corollary1",
            "corollary1_as_printed",
            "fixed",
            "off",
        ],
        "R": [math.inf, 0.3],
        "v_max": [math.inf, 0.05],
        "f_max": [math.inf, 0.01],
        "theta_dot0": [0.0, 0.1, -0.2],
        "dt_max": [0.01, 0.003],
    },
}


def _start(kind: str, text: Any) -> Any:
    """A start value as its type (xs:double's INF included)."""
    if text is None:
        return None
    if kind == "Integer":
        return int(text)
    if kind == "Real":
        return float(text)
    return text


def catalogue(model: str, fmu: Path) -> dict[str, Any]:
    """The JSON-able description of one built FMU (`model` is "plant" or "agents")."""
    md = read_model_description(str(fmu))
    table = importlib.import_module(f"fmus.{model}.model").VARIABLES
    by_base = {var.name: var for var in table}
    variables: dict[str, dict[str, Any]] = {}
    parameters: list[dict[str, Any]] = []
    inputs: list[dict[str, Any]] = []
    outputs: list[dict[str, Any]] = []
    for v in md.modelVariables:
        base, _ = names.split(v.name)
        entry = {
            "name": v.name,
            "base": base,
            "vr": v.valueReference,
            "type": v.type,
            "causality": v.causality,
            "start": _start(v.type, v.start),
        }
        variables[v.name] = entry
        var = by_base[base]
        if v.causality == "parameter":
            spec = var.spec
            assert spec is not None
            parameters.append(
                {
                    **entry,
                    "gt": spec.gt,
                    "ge": spec.ge,
                    "lt": spec.lt,
                    "le": spec.le,
                    "allow_inf": spec.allow_inf,
                    "choices": list(spec.choices),
                }
            )
        elif v.causality == "input":
            inputs.append({**entry, "derivative": var.derivative, "nominal": NOMINAL[model][base]})
        elif v.causality == "output":
            outputs.append(entry)
    return {
        "fmu": model,
        "path": str(fmu),
        "guid": md.guid,
        "identifier": md.coSimulation.modelIdentifier,
        "interpolates": bool(md.coSimulation.canInterpolateInputs),
        "variables": variables,
        "parameters": parameters,
        "inputs": inputs,
        "outputs": outputs,
        "n_vr": len(md.modelVariables),
        "groups": GROUPS[model],
        "variants": VARIANTS[model],
    }


def catalogues(folder: Path) -> dict[str, dict[str, Any]]:
    """The catalogue of every FMU of `folder` (DpsPlant.fmu, DpsAgents.fmu)."""
    out = {}
    for model, (_, identifier) in MODELS.items():
        path = folder / f"{identifier}.fmu"
        if not path.is_file():
            raise FileNotFoundError(f"{path} is missing: build the FMUs first (make fmus)")
        out[model] = catalogue(model, path.resolve())
    return out
