"""The built agents FMU: validation, simulation in fmpy, bad input, and FMU state."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy.validation import validate_fmu
from fmu_helpers import interface, per_agent, record, start, step

from fmus.agents.config import AgentsConfig
from fmus.agents.core import AgentsCore
from orchestrator.fmu.slave import FmuError

INPUTS = {
    "y[1]": 0.04,
    "y[2]": 0.0006,
    "w_minus[1]": 0.62,
    "w_plus[1]": 0.52,
    "w_minus[2]": 0.013,
    "w_plus[2]": 0.009,
}
OUTPUTS = ["theta[1]", "theta[2]", "theta_dot[1]", "theta_dot[2]", "u[1]", "u[2]", "f[1]", "f[2]"]


def test_validates_without_problems(agents_fmu):
    assert validate_fmu(str(agents_fmu)) == []


def test_interface_names_and_dependencies(agents_fmu):
    _, _, causality, deps = interface(agents_fmu)
    expected = per_agent(
        input=("y", "w_minus", "w_plus"),
        output=("theta", "theta_dot", "u", "f"),
        parameter=("m", "k", "d", "r", "theta0"),
    )
    assert {n: causality[n] for n in expected} == expected
    for n in ("law", "p", "eps", "R", "Gamma[1,1]", "Gamma[1,2]", "Gamma[2,1]", "Gamma[2,2]"):
        assert causality[n] == "parameter"
    assert deps["u[1]"] == ["y[1]", "y[2]"] and deps["theta[1]"] == []
    assert deps["f[2]"] == ["y[1]", "y[2]", "w_minus[2]", "w_plus[2]"]


def test_defaults_are_the_paper_values(agents_fmu):
    fmu = start(agents_fmu)
    starts = {v.name: v.start for v in fmu.md.modelVariables if v.causality == "parameter"}
    assert starts["law"] == "theorem1" and float(starts["R"]) == math.inf
    assert [float(starts[f"Gamma[{i},{j}]"]) for i in (1, 2) for j in (1, 2)] == [20, 10, 10, 20]
    assert [float(starts[f"theta0[{i}]"]) for i in (1, 2)] == [0.2, 0.8]
    for name, value in (("m", 1), ("k", 0.002), ("d", 0.5)):
        assert float(starts[f"{name}[1]"]) == value == float(starts[f"{name}[2]"])
    assert float(starts["p"]) == 1 and float(starts["eps"]) == 0.035
    fmu.free()


@pytest.mark.parametrize("law", ["theorem1", "theorem1_as_printed", "corollary1", "fixed", "off"])
def test_simulates_as_the_core_does(agents_fmu, law):
    fmu = start(agents_fmu, {"law": law}, INPUTS)
    core = AgentsCore(AgentsConfig(law=law))
    ins = [np.array([INPUTS[f"{n}[1]"], INPUTS[f"{n}[2]"]]) for n in ("y", "w_minus", "w_plus")]
    for k in range(300):
        out = core.outputs(*ins)
        want = [*out.theta, *out.theta_dot, *out.u, *out.f]
        assert fmu.get(OUTPUTS) == want
        step(fmu, k, 0.01)
        core.step(0.01, *ins)
    fmu.free()


BAD = [
    ({"Gamma[1,2]": 5.0}, "Gamma[1,2]", "Γ must be symmetric"),
    ({"Gamma[1,2]": 30.0, "Gamma[2,1]": 30.0}, "Gamma", "smallest eigenvalue is -10"),
    ({"m[1]": 0.0}, "m[1]", "> 0"),
    ({"p": 0.0}, "p", "> 0"),
    ({"p": -2.0}, "p", "> 0"),
    ({"theta0[2]": 0.99}, "theta0[2]", "outside [ε, l − ε]"),
    ({"theta0[1]": 0.0}, "theta0[1]", "outside [ε, l − ε]"),
    (
        {"law": "theorem2"},
        "law",
        "valid values are 'theorem1', 'theorem1_as_printed', "
        "'corollary1', 'corollary1_as_printed', 'fixed', 'off'",
    ),
    ({"R": math.nan}, "R", "> 0"),
    ({"k[2]": math.inf}, "k[2]", "not finite"),
]


@pytest.mark.parametrize(("params", "key", "phrase"), BAD)
def test_bad_parameter_fails_initialisation_with_error(agents_fmu, params, key, phrase):
    with pytest.raises(FmuError) as err:
        start(agents_fmu, params)
    assert err.value.status == 3, err.value
    assert err.value.call == "fmi2ExitInitializationMode"
    text = " ".join(err.value.messages)
    assert f"{key}:" in text and phrase in text, text


@pytest.mark.parametrize("name", ["y[1]", "w_minus[2]", "w_plus[1]"])
def test_nan_input_fails_the_step_with_error(agents_fmu, name):
    fmu = start(agents_fmu, inputs=INPUTS)
    step(fmu, 0, 0.01)
    fmu.set({name: math.nan})
    with pytest.raises(FmuError) as err:
        step(fmu, 1, 0.01)
    assert err.value.status == 3
    assert f"{name}: = nan is not finite" in " ".join(err.value.messages)
    fmu.free()


def test_wall_is_logged_once(agents_fmu):
    fmu = start(agents_fmu, {"theta_dot0[1]": -1.0, "d[1]": 0.0})
    for k in range(50):
        step(fmu, k, 0.01)
    assert fmu.get(["theta[1]", "theta_dot[1]"]) == [0.035, 0.0]
    walls = [r for r in fmu.log if r.status == 1 and "wall" in r.message]
    assert len(walls) == 1 and "agent 1" in walls[0].message
    fmu.free()


def test_state_get_set_is_bit_exact(agents_fmu):
    fmu = start(agents_fmu, {"theta_dot0[2]": -0.1}, INPUTS)
    for k in range(50):
        step(fmu, k, 0.01)
    state = fmu.slave.getFMUstate()
    runs = []
    for _ in range(2):
        fmu.slave.setFMUstate(state)
        runs.append(record(fmu, range(50, 150), 0.01, OUTPUTS))
    blob = fmu.slave.serializeFMUstate(state)
    other = start(agents_fmu, name="agents2")
    other.slave.setFMUstate(other.slave.deSerializeFMUstate(blob))
    out = record(other, range(50, 150), 0.01, OUTPUTS)
    assert runs[0] == runs[1] == out
    fmu.slave.freeFMUstate(state)
    fmu.free()
    other.free()


def test_input_derivatives_ramp_the_inputs_over_one_step(agents_fmu):
    """fmi2SetRealInputDerivatives: the FMU ramps y, w± for the next step, as the core does."""
    rates = {
        "y[1]": -0.002,
        "y[2]": 0.0001,
        "w_minus[1]": -0.03,
        "w_plus[1]": 0.01,
        "w_minus[2]": 0.0,
        "w_plus[2]": 0.002,
    }
    fmu = start(agents_fmu, inputs=INPUTS)
    assert fmu.md.coSimulation.canInterpolateInputs
    core = AgentsCore(AgentsConfig())
    ins = [np.array([INPUTS[f"{n}[1]"], INPUTS[f"{n}[2]"]]) for n in ("y", "w_minus", "w_plus")]
    rts = tuple(np.array([rates[f"{n}[1]"], rates[f"{n}[2]"]]) for n in ("y", "w_minus", "w_plus"))
    for k in range(20):
        names = list(rates)
        fmu.call(
            "fmi2SetRealInputDerivatives",
            lambda names=names: fmu.slave.setRealInputDerivatives(
                [fmu.vr[n] for n in names], [1] * len(names), [rates[n] for n in names]
            ),
        )
        step(fmu, k, 0.05)
        core.step(0.05, *ins, rts)
        out = core.outputs(*ins)
        assert fmu.get(OUTPUTS) == [*out.theta, *out.theta_dot, *out.u, *out.f]
    # The ramp matters: holding the inputs gives another trajectory.
    held = AgentsCore(AgentsConfig())
    for _ in range(20):
        held.step(0.05, *ins)
    assert np.max(np.abs(held.theta - core.theta)) > 1e-6
    fmu.free()


@pytest.mark.parametrize(("order", "phrase"), [(2, "only first derivatives")])
def test_higher_derivatives_are_refused(agents_fmu, order, phrase):
    fmu = start(agents_fmu)
    with pytest.raises(FmuError) as err:
        fmu.call(
            "fmi2SetRealInputDerivatives",
            lambda: fmu.slave.setRealInputDerivatives([fmu.vr["y[1]"]], [order], [1.0]),
        )
    assert err.value.status == 3 and phrase in " ".join(err.value.messages)
    fmu.free()
