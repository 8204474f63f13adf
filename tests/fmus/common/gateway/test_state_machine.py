"""The FMI 2.0 co-simulation state machine of the gateway: every call in every state.

The expected table is written out here from the Reference FMUs' masks (their fmi2Functions.c),
not taken from the gateway: their post-error state is Terminated, so the calls allowed after an
fmi2Error are those allowed in Terminated. Each state runs in a subprocess (gwdriver.py), with a
fresh instance of the GwFull probe for every call.
"""

from __future__ import annotations

import pytest
from gwtools import run_driver

I, IM, SC, SF, T, E = (
    "Instantiated",
    "InitializationMode",
    "StepComplete",
    "StepFailed",
    "Terminated",
    "Error",
)
LIVE = {I, IM, SC, SF, T, E}
GETTERS = {IM, SC, SF, T, E}
SETTERS = {I, IM, SC}
ALLOWED = {
    "SetDebugLogging": LIVE,
    "SetupExperiment": {I},
    "EnterInitializationMode": {I},
    "ExitInitializationMode": {IM},
    "Terminate": {SC, SF},
    "Reset": LIVE,
    "GetReal": GETTERS,
    "GetInteger": GETTERS,
    "GetBoolean": GETTERS,
    "GetString": GETTERS,
    "SetReal": SETTERS,
    "SetInteger": SETTERS,
    "SetBoolean": SETTERS,
    "SetString": SETTERS,
    "GetFMUstate": LIVE,
    "SetFMUstate": LIVE,
    "FreeFMUstate": LIVE,
    "SerializedFMUstateSize": LIVE,
    "SerializeFMUstate": LIVE,
    "DeSerializeFMUstate": LIVE,
    "GetDirectionalDerivative": GETTERS,
    "SetRealInputDerivatives": SETTERS,
    "GetRealOutputDerivatives": {SC, SF, T, E},
    "DoStep": {SC},
    "CancelStep": set(),  # only while an asynchronous step is pending: never here
    "GetStatus": {SC, SF, T, E},
    "GetRealStatus": {SC, SF, T, E},
    "GetIntegerStatus": {SC, SF, T, E},
    "GetBooleanStatus": {SC, SF, T, E},
    "GetStringStatus": {SC, SF, T, E},
    "FreeInstance": LIVE,
}
#: What an allowed call returns when it is not fmi2OK.
ALLOWED_STATUS = {
    "GetDirectionalDerivative": 3,  # not supported (providesDirectionalDerivative = false)
    "GetStatus": 2,  # no asynchronous step to report on: fmi2Discard
    "GetIntegerStatus": 2,
    "GetStringStatus": 2,
}


@pytest.mark.parametrize("state", [I, IM, SC, SF, T, E])
def test_every_call_in_every_state(probe_fmus, tmp_path, state):
    table = run_driver("table", {"fmu": str(probe_fmus["GwFull"]), "state": state}, tmp_path)
    assert set(table) == set(ALLOWED)
    wrong = []
    for call, result in sorted(table.items()):
        refusal = f"fmi2{call} is not allowed in state {state}"
        refused = any(refusal in m for m in result["messages"])
        if state in ALLOWED[call]:
            expected = ALLOWED_STATUS.get(call, 0)
            if refused or result["status"] != expected:
                wrong.append(f"{call}: allowed, expected {expected}, got {result}")
        elif not refused or result["status"] != 3:
            wrong.append(f"{call}: refused, expected 3 and '{refusal}', got {result}")
    assert not wrong, "\n".join(wrong)


def test_every_call_after_free_instance_is_an_error_without_a_crash(probe_fmus, tmp_path):
    table = run_driver("table", {"fmu": str(probe_fmus["GwFull"]), "state": "Freed"}, tmp_path)
    for call, result in table.items():
        if call != "FreeInstance":
            assert result["status"] == 3, (call, result)
        assert result["all"] == [], (call, result)  # no instance, no logger: nothing touched


ISSUE_SEQUENCES = [
    # enter or exit initialization mode twice, exit without enter
    ["SetupExperiment", "EnterInitializationMode", "EnterInitializationMode"],
    ["EnterInitializationMode", "ExitInitializationMode", "ExitInitializationMode"],
    ["ExitInitializationMode"],
    # setupExperiment after initialization or after doStep
    ["EnterInitializationMode", "ExitInitializationMode", "SetupExperiment"],
    ["EnterInitializationMode", "ExitInitializationMode", "DoStep", "SetupExperiment"],
    # terminate before init, or twice
    ["Terminate"],
    ["EnterInitializationMode", "ExitInitializationMode", "Terminate", "Terminate"],
    # setReal, getReal or doStep after terminate
    ["EnterInitializationMode", "ExitInitializationMode", "Terminate", "SetReal"],
    ["EnterInitializationMode", "ExitInitializationMode", "Terminate", "DoStep"],
]


def test_the_issues_call_sequences_are_refused_at_their_last_call(probe_fmus, tmp_path):
    report = run_driver(
        "sequence", {"fmu": str(probe_fmus["GwFull"]), "sequences": ISSUE_SEQUENCES}, tmp_path
    )
    for sequence, results in zip(ISSUE_SEQUENCES, report["results"], strict=True):
        *before, (last, status, messages) = results
        assert all(s == 0 for _, s, _ in before), results
        assert last == sequence[-1] and status == 3, results
        assert any(f"fmi2{last} is not allowed in state" in m for m in messages), results
    # getReal after terminate is allowed (FMI 2.0: values can be inquired in Terminated)
    report = run_driver(
        "sequence",
        {
            "fmu": str(probe_fmus["GwFull"]),
            "sequences": [
                ["EnterInitializationMode", "ExitInitializationMode", "Terminate", "GetReal"]
            ],
        },
        tmp_path,
    )
    assert [s for _, s, _ in report["results"][0]] == [0, 0, 0, 0]


def test_after_an_error_only_the_error_states_calls_and_reset_work(probe_fmus, tmp_path):
    sequence = [
        "EnterInitializationMode",
        "EnterInitializationMode",  # refused: the instance is in Error now
        "SetReal",  # refused in Error
        "GetReal",  # allowed in Error (for debugging)
        "Reset",  # back to Instantiated
        "SetupExperiment",
        "EnterInitializationMode",
        "ExitInitializationMode",
        "DoStep",
    ]
    report = run_driver(
        "sequence", {"fmu": str(probe_fmus["GwFull"]), "sequences": [sequence]}, tmp_path
    )
    results = report["results"][0]
    assert [s for _, s, _ in results] == [0, 3, 3, 0, 0, 0, 0, 0, 0], results
    assert any("fmi2SetReal is not allowed in state Error" in m for m in results[2][2])


def test_a_rollback_leaves_the_error_state(probe_fmus, tmp_path):
    """fmi2SetFMUstate is the way back from fmi2Error: the state machine is part of the state."""
    report = run_driver("rollback", {"fmu": str(probe_fmus["GwFull"])}, tmp_path)
    assert report["error_step"] == 3
    assert report["refused_in_error"] == 3
    assert report["set"] == 0
    assert report["step_after_rollback"] == 0
