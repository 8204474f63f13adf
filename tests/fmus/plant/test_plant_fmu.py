"""The built plant FMU: validation, simulation in fmpy, bad input, and FMU state."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest
from fmpy.validation import validate_fmu
from fmu_helpers import FmuInstance, interface, per_agent, record, start, step

from fmus.plant.config import PlantConfig
from fmus.plant.core import PlantCore
from orchestrator.fmu.slave import FmuError


def test_validates_without_problems(plant_fmu):
    assert validate_fmu(str(plant_fmu)) == []


def test_interface_names_and_dependencies(plant_fmu):
    root, names, causality, deps = interface(plant_fmu)
    expected = per_agent(input=("theta", "theta_dot", "u"), output=("y", "w_minus", "w_plus"))
    assert {n: causality[n] for n in expected} == expected
    assert causality["w_norm"] == "output"
    assert [n for n in names if n.startswith("w_profile[")] == [
        f"w_profile[{k}]" for k in range(1, 22)
    ]
    assert deps["y[2]"] == ["theta[2]"] and deps["w_plus[1]"] == ["theta[1]"]
    assert deps["w_norm"] == [] and deps["w_profile[3]"] == []
    cs = root.find("CoSimulation")
    assert cs.get("canGetAndSetFMUstate") == "true" and cs.get("canSerializeFMUstate") == "true"


def test_defaults_simulate_the_paper_plant_as_the_core_does(plant_fmu):
    fmu = start(plant_fmu)
    core = PlantCore(PlantConfig(n_profile=21))
    core.set_positions(np.array([0.2, 0.8]))
    names = ["w_norm", "y[1]", "y[2]", "w_minus[1]", "w_plus[2]", "w_profile[5]"]
    h = 0.05
    norms = []
    for k in range(400):
        got = fmu.get(names)
        norms.append(got[0])
        out = core.outputs()
        want = [out.w_norm, out.y[0], out.y[1], out.w_minus[0], out.w_plus[1], out.w_profile[4]]
        assert got == want  # the same numerics, bit for bit
        step(fmu, k, h)
        core.step(k * h, h, np.array([0.2, 0.8]), np.zeros(2), np.zeros(2))
    # Without control the paper's field decays slowly (a1 π² > a2 + a3): Fig. 1.
    assert np.all(np.diff(norms) < 0)
    fmu.free()


def test_y_at_initialisation_is_taken_at_the_set_positions(plant_fmu):
    fmu = FmuInstance(plant_fmu, "plant")
    fmu.slave.setupExperiment(startTime=0.0)
    fmu.slave.enterInitializationMode()
    y_default = fmu.get(["y[1]"])[0]
    fmu.set({"theta[1]": 0.5})
    y_moved = fmu.get(["y[1]"])[0]
    core = PlantCore(PlantConfig())
    core.set_positions(np.array([0.5, 0.8]))
    assert y_moved == core.outputs().y[0] != y_default
    fmu.free()


BAD_PARAMETERS = [
    ({"a1": 0.0}, "a1", "> 0"),
    ({"a1": -0.1}, "a1", "> 0"),
    ({"eps": 0.0}, "eps", "> 0"),
    ({"eps": 0.6}, "eps", "2ε < l"),
    ({"n_cells": 10}, "n_cells", "too small to resolve the box"),
    ({"delay_profile": "sine", "tau_amp": 0.5, "tau_omega": 2.5}, "tau_omega", "τ'(t) ≤ η < 1"),
    ({"delay_profile": "table", "tau_table": "0:1, 1:2.2"}, "tau_table", "τ'(t) ≤ η < 1"),
    ({"tau": -1.0}, "tau", ">= 0"),
    ({"a2": math.nan}, "a2", "not finite"),
    ({"l": math.inf}, "l", "not finite"),
    ({"delay_profile": "cosine"}, "delay_profile", "valid values are"),
    ({"history": "table"}, "history_table", "is empty"),
]


@pytest.mark.parametrize(("params", "key", "phrase"), BAD_PARAMETERS)
def test_bad_parameter_fails_initialisation_with_error(plant_fmu, params, key, phrase):
    with pytest.raises(FmuError) as err:
        start(plant_fmu, params)
    assert err.value.status == 3, err.value  # fmi2Error, not fmi2Fatal
    assert err.value.call == "fmi2ExitInitializationMode"
    text = " ".join(err.value.messages)
    assert f"{key}:" in text and phrase in text, text


@pytest.mark.parametrize("name", ["u[1]", "theta[2]", "theta_dot[1]"])
@pytest.mark.parametrize("value", [math.nan, math.inf])
def test_non_finite_input_fails_the_step_with_error(plant_fmu, name, value):
    fmu = start(plant_fmu)
    step(fmu, 0, 0.01)
    fmu.set({name: value})
    with pytest.raises(FmuError) as err:
        step(fmu, 1, 0.01)
    assert err.value.status == 3
    assert name in " ".join(err.value.messages) and "not finite" in " ".join(err.value.messages)
    fmu.free()


def test_agent_outside_the_domain_is_accepted_with_one_warning(plant_fmu):
    fmu = start(plant_fmu)
    fmu.set({"theta[1]": -0.01, "u[1]": -1.0})
    for k in range(3):
        step(fmu, k, 0.01)
    warnings = [r for r in fmu.log if r.status == 1]
    assert len(warnings) == 1 and "theta[1]" in warnings[0].message
    assert math.isfinite(fmu.get(["y[1]"])[0])
    fmu.free()


def test_state_get_set_is_bit_exact(plant_fmu):
    params = {"delay_profile": "sine", "tau": 1.0, "tau_amp": 0.3}
    inputs = {"u[1]": -2.0, "u[2]": -1.0, "theta_dot[1]": 0.05}
    fmu = start(plant_fmu, params, inputs)
    names = ["w_norm", "y[1]", "y[2]", "w_plus[1]", "w_profile[10]"]
    for k in range(120):
        step(fmu, k, 0.01)
    state = fmu.slave.getFMUstate()
    first = record(fmu, range(120, 240), 0.01, names)
    fmu.slave.setFMUstate(state)
    second = record(fmu, range(120, 240), 0.01, names)
    assert first == second
    # Serialized, into a fresh instance.
    blob = fmu.slave.serializeFMUstate(state)
    other = start(plant_fmu, name="plant2")
    other.slave.setFMUstate(other.slave.deSerializeFMUstate(blob))
    third = record(other, range(120, 240), 0.01, names)
    assert first == third
    fmu.slave.freeFMUstate(state)
    fmu.free()
    other.free()


def test_garbage_state_bytes_are_an_error_not_a_crash(plant_fmu):
    fmu = start(plant_fmu)
    with pytest.raises(FmuError) as err:
        fmu.call("fmi2DeSerializeFMUstate", lambda: fmu.slave.deSerializeFMUstate(b"not a state"))
    assert err.value.status == 3
    assert "not a serialized FMU state of this FMU" in " ".join(err.value.messages)
    fmu.free()


def test_u_derivative_ramps_the_actuation_and_other_inputs_refuse_it(plant_fmu):
    fmu = start(plant_fmu, inputs={"u[1]": -1.0, "u[2]": -0.5})
    core = PlantCore(PlantConfig(n_profile=21))
    core.set_positions(np.array([0.2, 0.8]))
    for k in range(10):
        fmu.call(
            "fmi2SetRealInputDerivatives",
            lambda: fmu.slave.setRealInputDerivatives(
                [fmu.vr["u[1]"], fmu.vr["u[2]"]], [1, 1], [0.3, -0.2]
            ),
        )
        step(fmu, k, 0.05)
        core.step(
            k * 0.05,
            0.05,
            np.array([0.2, 0.8]),
            np.zeros(2),
            np.array([-1.0, -0.5]),
            np.array([0.3, -0.2]),
        )
        assert fmu.get(["w_norm", "y[1]"]) == [core.outputs().w_norm, core.outputs().y[0]]
    with pytest.raises(FmuError) as err:
        fmu.call(
            "fmi2SetRealInputDerivatives",
            lambda: fmu.slave.setRealInputDerivatives([fmu.vr["theta[1]"]], [1], [0.1]),
        )
    assert err.value.status == 3
    assert "theta[1]: cannot be interpolated" in " ".join(err.value.messages)
    fmu.free()


@pytest.mark.parametrize("fixture", ["plant_fmu", "agents_fmu"])
def test_units_are_declared_with_si_base_units(request, fixture):
    with zipfile.ZipFile(request.getfixturevalue(fixture)) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    units = {u.get("name"): u.find("BaseUnit").attrib for u in root.find("UnitDefinitions")}
    declared = {
        v.get("name"): v.find("Real").get("unit")
        for v in root.find("ModelVariables")
        if v.find("Real") is not None
    }
    expected = {"theta[1]": "m", "eps": "m"}
    if fixture == "plant_fmu":
        expected |= {
            "a1": "m2/s",
            "a2": "1/s",
            "tau": "s",
            "tau_omega": "rad/s",
            "theta_dot[2]": "m/s",
        }
        assert declared["w_norm"] is None and declared["u[1]"] is None  # w carries no unit
    else:
        expected |= {"f[2]": "N", "m[1]": "kg", "d[2]": "N.s/m", "k[1]": "N/m", "R": "m"}
    for name, unit in expected.items():
        assert declared[name] == unit, name
        assert unit in units
    assert units.get("N") == {"kg": "1", "m": "1", "s": "-2"} or fixture == "plant_fmu"
    assert units["m"] == {"m": "1"}


@pytest.mark.parametrize("table", ["/etc/passwd", "../../../../etc/passwd"])
def test_the_history_table_is_read_only_from_inside_the_resources(plant_fmu, table):
    with pytest.raises(FmuError) as err:
        start(plant_fmu, {"history": "table", "history_table": table})
    text = " ".join(err.value.messages)
    assert err.value.status == 3 and "history_table" in text and "outside" in text, text
    assert "root:" not in text and "daemon" not in text


def _corrupt(blob: bytes, how: str) -> bytes:
    """A serialized state whose header (40 bytes) is intact and whose model bytes are not."""
    body = bytearray(blob[40:])
    if how == "crc":  # a flipped bit in an array's data: the zip CRC fails
        body[len(body) // 2] ^= 0x10
    elif how == "compression":  # the first entry's compression method: an unknown one
        k = body.find(b"PK\x01\x02")
        body[k + 10] = 0x63
    elif how == "directory":  # the central directory's signature
        k = body.rfind(b"PK\x01\x02")
        body[k + 2] ^= 0xFF
    return blob[:40] + bytes(body)


@pytest.mark.parametrize("how", ["crc", "compression", "directory"])
def test_corrupt_state_bytes_are_refused_when_deserialized_without_a_traceback(plant_fmu, how):
    fmu = start(plant_fmu)
    state = fmu.slave.getFMUstate()
    blob = fmu.slave.serializeFMUstate(state)
    with pytest.raises(FmuError) as err:
        fmu.call(
            "fmi2DeSerializeFMUstate", lambda: fmu.slave.deSerializeFMUstate(_corrupt(blob, how))
        )
    text = " ".join(err.value.messages)
    assert err.value.status == 3
    assert "fmi2DeSerializeFMUstate: the serialized FMU state is unreadable" in text, text
    assert "Traceback" not in text, text
    # The instance is usable again the FMI way: roll back to a good state.
    fmu.call("fmi2SetFMUstate", lambda: fmu.slave.setFMUstate(state))
    step(fmu, 0, 0.01)
    fmu.free()


def test_a_readable_state_the_plant_cannot_have_made_is_refused_when_set(plant_fmu):
    from fmus.common.state import state_from_bytes, state_to_bytes

    fmu = start(plant_fmu)
    state = fmu.slave.getFMUstate()
    blob = fmu.slave.serializeFMUstate(state)
    content = state_from_bytes(blob[40:])
    content["meta"]["strings"] = 5  # a JSON number where a list of strings belongs
    body = state_to_bytes(content)
    forged = blob[:32] + len(body).to_bytes(8, "little") + body
    bad = fmu.slave.deSerializeFMUstate(forged)
    with pytest.raises(FmuError) as err:
        fmu.call("fmi2SetFMUstate", lambda: fmu.slave.setFMUstate(bad))
    text = " ".join(err.value.messages)
    assert "fmi2SetFMUstate: state: is not a state of this model: its strings must be" in text
    assert "Traceback" not in text, text
    fmu.call("fmi2SetFMUstate", lambda: fmu.slave.setFMUstate(state))
    step(fmu, 0, 0.01)
    fmu.free()
