"""Both built FMUs refuse, with fmi2Error and a message naming the thing and its bound: steps of
unbounded work, histories too large for memory, outputs an input made non-finite, communication
points that do not follow each other, parameters outside their own bounds whether used or not;
and they declare the true dependencies of their initial unknowns."""

from __future__ import annotations

import math
import time
import xml.etree.ElementTree as ET
import zipfile

import pytest
from fmpy.validation import validate_fmu
from fmu_helpers import FmuInstance, start, step

from orchestrator.fmu.slave import FmuError

SENSED = {"y[1]": 0.04, "y[2]": 0.001, "w_minus[1]": 0.6, "w_plus[1]": 0.5}


@pytest.fixture(params=["plant", "agents"])
def fmu_path(request, plant_fmu, agents_fmu):
    return plant_fmu if request.param == "plant" else agents_fmu


def refused(err: pytest.ExceptionInfo, *phrases: str) -> str:
    text = " ".join(err.value.messages)
    assert err.value.status == 3, err.value
    for phrase in phrases:
        assert phrase in text, text
    return text


def test_a_step_of_unbounded_work_is_refused_naming_h_dt_max_and_the_limit(fmu_path):
    fmu = start(fmu_path)
    with pytest.raises(FmuError) as err:
        fmu.call("fmi2DoStep", lambda: fmu.slave.doStep(0.0, 1e6))
    refused(err, "communicationStepSize", "1e+06", "dt_max = 0.01", "max_internal_steps")
    fmu.free()


@pytest.mark.parametrize(
    ("params", "h", "phrases"),
    [
        # h/dt_max overflows: the count is inf, not an OverflowError
        ({"dt_max": 5e-324}, 0.01, ("communicationStepSize", "needs inf internal steps")),
        # a stiff vehicle shortens the check intervals: the limit counts those too (it used
        # to count h/dt_max alone, and a d of 1e20 ran 1e18 intervals: a hang)
        ({"d[2]": 2e7}, 0.01, ("needs 2e+05 internal steps", "(k[2] + d[2])/m[2] = 2e+07")),
        ({"m[1]": 5e-324}, 0.01, ("needs inf internal steps", "(k[1] + d[1])/m[1] = inf")),
    ],
)
def test_the_agents_count_every_interval_against_the_limit(agents_fmu, params, h, phrases):
    fmu = start(agents_fmu, params, inputs=SENSED)
    with pytest.raises(FmuError) as err:
        fmu.call("fmi2DoStep", lambda: fmu.slave.doStep(0.0, h))
    refused(err, "max_internal_steps", *phrases)
    fmu.free()


def test_a_plant_step_too_short_for_any_history_is_refused_with_its_size(plant_fmu):
    fmu = start(plant_fmu)
    with pytest.raises(FmuError) as err:
        fmu.call("fmi2DoStep", lambda: fmu.slave.doStep(0.0, 5e-324))  # 2 s / 5e-324 rows
    refused(err, "max_history_mib", "would need inf MiB")
    fmu.free()


def test_a_plant_step_of_too_many_cell_steps_is_refused_before_it_runs(plant_fmu):
    # Found while adding make fuzz's combo trials: with no delay (so no history to limit) a million
    # cells and dt_max = 1e-4, one step of h = 0.01 (100 internal steps, far below
    # max_internal_steps) took 23 s, and h = 1 would have taken 40 minutes.
    fmu = start(plant_fmu, {"n_cells": 1_000_000, "tau": 0.0, "dt_max": 1e-4})
    t0 = time.perf_counter()
    with pytest.raises(FmuError) as err:
        fmu.call("fmi2DoStep", lambda: fmu.slave.doStep(0.0, 0.01))
    assert time.perf_counter() - t0 < 1.0
    refused(
        err,
        "communicationStepSize",
        "needs 100 internal steps of at most dt_max = 0.0001 s of n_cells = 1000000 cells",
        "1e+08 cell steps, more than max_cell_steps = 1.2e+07",
    )
    fmu.free()
    # at the default grid the limit is max_internal_steps' own: 10000 steps of 1200 cells
    fmu = start(plant_fmu, {"max_internal_steps": 20_000})
    with pytest.raises(FmuError) as err:
        fmu.call("fmi2DoStep", lambda: fmu.slave.doStep(0.0, 100.01))
    refused(err, "1.2e+07 cell steps", "max_cell_steps")
    fmu.free()
    # Found by make fuzz's combo trials (a hang, plant:combo:583 of seed 2): at 974271 cells,
    # 2·n_cells = 2·3·324757 makes the FFTs 26 times slower, and one internal step took 2.7 s
    # against 0.2 s at a million cells. Such a step is counted 13.5 times.
    fmu = start(plant_fmu, {"n_cells": 974_271, "tau": 0.0})
    with pytest.raises(FmuError) as err:
        fmu.call("fmi2DoStep", lambda: fmu.slave.doStep(0.0, 0.01))
    refused(
        err,
        "needs 1 internal steps",
        "of n_cells = 974271 cells each counted 13.5 times (2·n_cells = 1948542 has the prime "
        "factor 324757, a slow length for the transforms), 1.315e+07 cell steps",
        "a size with small factors",
    )
    fmu.free()
    # raised on purpose, it allows the step
    fmu = start(plant_fmu, {"n_cells": 100_000, "tau": 0.0, "max_cell_steps": 2e6})
    fmu.call("fmi2DoStep", lambda: fmu.slave.doStep(0.0, 0.2))  # 20 steps of 1e5 cells
    fmu.free()


def test_a_limit_raised_on_purpose_allows_the_longer_step(agents_fmu):
    fmu = start(agents_fmu, {"max_internal_steps": 1000})
    fmu.call("fmi2DoStep", lambda: fmu.slave.doStep(0.0, 5.0))  # 500 intervals of 0.01 s
    fmu.free()


@pytest.mark.parametrize(
    ("params", "phrase"), [({"tau": 1e6}, "9.155e+05 MiB"), ({"dt_max": 1e-12}, "MiB")]
)
def test_a_history_too_large_is_refused_at_initialisation_with_its_size(plant_fmu, params, phrase):
    with pytest.raises(FmuError) as err:
        start(plant_fmu, params)
    refused(err, "max_history_mib", "delay history would need", phrase)


@pytest.mark.parametrize(
    ("dt_max", "size"),
    [
        (1e-12, "1.831e+10 MiB"),  # 17 PiB: no process can have it (numpy's MemoryError)
        (1e-16, "1.831e+14 MiB"),  # beyond any array (numpy's ValueError: array is too big)
    ],
)
def test_a_history_within_a_raised_limit_that_cannot_be_allocated_is_named(plant_fmu, dt_max, size):
    # Found by make fuzz's combo trials: max_history_mib = 7.4e5 with dt_max = 9.9e-8 let
    # the history through its check, and the allocation's MemoryError was an internal error
    # with a traceback.
    with pytest.raises(FmuError) as err:
        start(plant_fmu, {"dt_max": dt_max, "max_history_mib": 1e300})
    text = refused(err, "max_history_mib", f"delay history of {size}", "could not be allocated")
    assert "Traceback" not in text and ": internal " not in text


@pytest.mark.parametrize(
    ("fmu_name", "inputs", "culprit"),
    [
        ("plant", {"u[1]": 1e308}, "u[1]: = 1e+308 made"),
        ("agents", {**SENSED, "y[1]": 1e308}, "y[1]: = 1e+308 made"),
    ],
)
def test_an_input_that_makes_an_output_non_finite_is_named(
    plant_fmu, agents_fmu, fmu_name, inputs, culprit
):
    path = plant_fmu if fmu_name == "plant" else agents_fmu
    fmu = start(path)
    fmu.set(inputs)  # a finite value is accepted; the step it overflows is refused
    with pytest.raises(FmuError) as err:
        step(fmu, 0, 0.01)
    refused(err, culprit, "non-finite")
    fmu.free()


def test_large_finite_inputs_that_do_not_overflow_stay_accepted(plant_fmu, agents_fmu):
    plant = start(plant_fmu)
    plant.set({"u[1]": 1e6})
    step(plant, 0, 0.01)
    assert all(math.isfinite(v) for v in plant.get(["w_norm", "y[1]"]))
    plant.free()
    agents = start(agents_fmu, inputs={**SENSED, "y[1]": 1e3})
    step(agents, 0, 0.01)
    assert all(math.isfinite(v) for v in agents.get(["theta[1]", "u[1]"]))
    agents.free()


@pytest.mark.parametrize("t", [math.nan, math.inf, -0.01, 0.02])
def test_the_agents_refuse_a_communication_point_that_does_not_follow(agents_fmu, t):
    fmu = start(agents_fmu, inputs=SENSED)
    step(fmu, 0, 0.01)  # now at t = 0.01: nan, inf, going back and a gap are refused
    with pytest.raises(FmuError) as err:
        fmu.call("fmi2DoStep", lambda: fmu.slave.doStep(t, 0.01))
    refused(err, "currentCommunicationPoint", "does not continue")
    fmu.free()


@pytest.mark.parametrize(
    ("params", "key"),
    [
        ({"history_amp": math.inf}, "history_amp"),
        ({"tau_amp": math.inf}, "tau_amp"),
        ({"tau_table": "0:1, x"}, "tau_table"),
    ],
)
def test_a_parameter_the_active_options_do_not_use_is_still_checked(plant_fmu, params, key):
    with pytest.raises(FmuError) as err:
        start(plant_fmu, params)  # the history is 'paper' and the delay 'constant'
    refused(err, f"{key}:")


def test_initial_unknowns_declare_their_true_dependencies(fmu_path):
    assert validate_fmu(str(fmu_path)) == []
    with zipfile.ZipFile(fmu_path) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    variables = root.find("ModelVariables").findall("ScalarVariable")
    name = {k + 1: v.get("name") for k, v in enumerate(variables)}
    causality = {v.get("name"): v.get("causality") for v in variables}
    structure = root.find("ModelStructure")
    outputs = {name[int(u.get("index"))]: u for u in structure.find("Outputs")}
    initial = {name[int(u.get("index"))]: u for u in structure.find("InitialUnknowns")}
    assert set(initial) == set(outputs)
    for out, unknown in initial.items():
        deps = [name[int(d)] for d in unknown.get("dependencies").split()]
        inputs = [d for d in deps if causality[d] == "input"]
        # The same inputs as the output's direct feedthrough: no loop through y → u → y.
        assert inputs == [name[int(d)] for d in outputs[out].get("dependencies").split()], out
        assert {d for d in deps if causality[d] != "input"} == {
            n for n, c in causality.items() if c == "parameter"
        }
    if "theta[1]" in initial and causality["theta[1]"] == "output":  # the agents
        assert [
            d
            for d in initial["u[1]"].get("dependencies").split()
            if causality[name[int(d)]] == "input"
        ]
        assert not [
            d
            for d in initial["theta[1]"].get("dependencies").split()
            if causality[name[int(d)]] == "input"
        ]


def _outputs(fmu) -> list[str]:
    return [v.name for v in fmu.md.modelVariables if v.causality == "output"]


def test_a_rollback_after_an_error_steps_again_as_before(fmu_path):
    # FMI 2.0: after fmi2Error, fmi2SetFMUstate to an earlier state is the way on. The
    # instance's failure belongs to the state it happened in, not to the rolled-back one.
    fmu = start(fmu_path, inputs=SENSED if "Agents" in fmu_path.name else None)
    step(fmu, 0, 0.01)
    state = fmu.slave.getFMUstate()
    step(fmu, 1, 0.01)
    want = fmu.get(_outputs(fmu))
    fmu.slave.setFMUstate(state)
    with pytest.raises(FmuError) as err:
        fmu.call("fmi2DoStep", lambda: fmu.slave.doStep(0.01, math.nan))
    refused(err, "communicationStepSize")
    fmu.call("fmi2SetFMUstate", lambda: fmu.slave.setFMUstate(state))
    step(fmu, 1, 0.01)
    assert fmu.get(_outputs(fmu)) == want
    # A state taken after the failure keeps it: stepping from there is refused again.
    with pytest.raises(FmuError):
        fmu.call("fmi2DoStep", lambda: fmu.slave.doStep(0.02, -1.0))
    failed = fmu.slave.getFMUstate()
    fmu.slave.setFMUstate(state)
    fmu.slave.setFMUstate(failed)
    with pytest.raises(FmuError):
        fmu.call("fmi2DoStep", lambda: fmu.slave.doStep(0.02, 0.01))
    fmu.slave.freeFMUstate(failed)
    fmu.slave.freeFMUstate(state)
    fmu.free()


@pytest.mark.parametrize("t0", [math.nan, math.inf, -math.inf])
def test_a_start_time_that_is_not_finite_is_refused_naming_it(fmu_path, t0):
    fmu = FmuInstance(fmu_path, "fmu")
    with pytest.raises(FmuError) as err:
        fmu.call("fmi2SetupExperiment", lambda: fmu.slave.setupExperiment(startTime=t0))
    refused(err, "startTime: =", "is not finite")
    fmu.free()


@pytest.mark.parametrize(("t0", "accepted"), [(1e16, False), (-1e16, False), (1e9, True)])
def test_a_step_below_the_resolution_of_the_time_is_refused(fmu_path, t0, accepted):
    fmu = start(fmu_path, inputs=SENSED if "Agents" in fmu_path.name else None, start_time=t0)
    do = lambda: fmu.call("fmi2DoStep", lambda: fmu.slave.doStep(t0, 0.01))  # noqa: E731
    if accepted:
        do()
        assert fmu.slave.getRealStatus(2) == t0 + 0.01  # fmi2LastSuccessfulTime
    else:
        with pytest.raises(FmuError) as err:
            do()  # t0 + 0.01 == t0: it would not advance time
        refused(err, "communicationStepSize", "below the resolution of the time")
    fmu.free()
