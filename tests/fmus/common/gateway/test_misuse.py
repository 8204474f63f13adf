"""Misuse that crashed the host or ended in fmi2Fatal with pythonfmu's binary: each is an
fmi2Error with a message now (or, for a freed instance, an fmi2Error without any logging).

Every case runs in its own subprocess (gwdriver.py misuse), so a crash fails only that test.
"""

from __future__ import annotations

import pytest
from gwtools import run_driver


def _misuse(fmu, case: str, tmp_path, **extra) -> dict:
    report = run_driver("misuse", {"fmu": str(fmu), "case": case, **extra}, tmp_path)
    assert report["instantiated"], report
    return report


def _error(result, *phrases: str) -> None:
    status, messages = result
    assert status == 3, result
    assert any(all(p in m for p in phrases) for m in messages), result


def test_a_second_free_fmu_state_is_an_error(probe_fmus, tmp_path):
    report = _misuse(probe_fmus["GwFull"], "double_free_state", tmp_path)
    assert report["first"] == [0, []] and report["nulled"]  # FMI 2.0: *FMUstate becomes NULL
    _error(report["second"], "fmi2FreeFMUstate", "is not a live FMU state of this instance")
    assert report["null_ok"] == [0, []]  # a NULL state is ignored, as FMI 2.0 says


def test_a_freed_state_is_refused_by_every_call(probe_fmus, tmp_path):
    report = _misuse(probe_fmus["GwFull"], "set_freed_state", tmp_path)
    _error(report["set"], "fmi2SetFMUstate", "is not a live FMU state")
    _error(report["serialize"], "fmi2SerializeFMUstate", "is not a live FMU state")
    _error(report["size"], "fmi2SerializedFMUstateSize", "is not a live FMU state")
    _error(report["null"], "fmi2SetFMUstate", "(NULL)")
    _error(report["garbage"], "fmi2SetFMUstate", "is not a live FMU state")


def test_another_instances_state_is_refused(probe_fmus, tmp_path):
    report = _misuse(probe_fmus["GwFull"], "foreign_state", tmp_path)
    _error(report["set"], "fmi2SetFMUstate", "another instance's")
    _error(report["free"], "fmi2FreeFMUstate", "is not a live FMU state")
    assert report["owner_still_has_it"] == [0, []]


def test_calls_after_free_instance_and_a_second_free_do_not_crash(probe_fmus, tmp_path):
    report = _misuse(probe_fmus["GwFull"], "after_free", tmp_path)
    for call in ("doStep", "getReal", "setDebugLogging", "garbage"):
        assert report[call] == [3, []], (call, report[call])


@pytest.mark.parametrize("model", ["GwFull", "plant"])
def test_a_freed_state_is_refused_after_a_new_one_took_its_memory(
    probe_fmus, paper_fmus, tmp_path, model
):
    fmu = paper_fmus["plant"] if model == "plant" else probe_fmus["GwFull"]
    report = _misuse(fmu, "reused_state", tmp_path)
    assert report["distinct"]  # handles are never handed out twice
    for result in report["set_stale"]:
        _error(result, "fmi2SetFMUstate", "is not a live FMU state")
    for result in report["free_stale"]:
        _error(result, "fmi2FreeFMUstate", "is not a live FMU state")
    assert all(r == [0, []] for r in report["set_fresh"])


@pytest.mark.parametrize("model", ["GwFull", "plant"])
def test_a_freed_instance_is_refused_after_a_new_one_took_its_memory(
    probe_fmus, paper_fmus, tmp_path, model
):
    fmu = paper_fmus["plant"] if model == "plant" else probe_fmus["GwFull"]
    report = _misuse(fmu, "reused_instance", tmp_path)
    assert report["distinct"]
    assert all(r == [3, []] for r in report["setup_stale"])  # freed: nobody to log it
    # neither set up nor freed through the old handle
    assert all(r == [0, 0, 0] for r in report["successor"])


@pytest.mark.parametrize("peer", ["agents", "plant"])
def test_another_gateways_instances_and_states_are_foreign(paper_fmus, tmp_path, peer):
    # Found by make fuzz: each gateway counted its handles from the same start, so the plant's
    # first instance and state had the agents' values, and the plant took the agents' state
    # for its own (and would have freed it). The peer "plant" is a second extraction.
    fmu = paper_fmus["plant"]
    report = _misuse(fmu, "other_gateway", tmp_path, peer=str(paper_fmus[peer]))
    assert report["distinct"]
    for result in report["set_theirs"]:
        _error(result, "fmi2SetFMUstate", "is not a live FMU state")
    for result in report["free_theirs"]:
        _error(result, "fmi2FreeFMUstate", "is not a live FMU state")
    assert all(r == [0, []] for r in report["set_own"] + report["peer_set_own"])
    assert report["setup_peer"] == [3, []]  # not an instance of this library: nobody to log it
    assert report["peer_alive"] == [0, []]  # neither set up nor freed through this library
    assert report["reloaded_distinct"]
    assert report["reloaded_stale"] == [3, []]


@pytest.mark.parametrize(
    ("model", "fail", "phrase"),
    [
        ("GwFull", ["Integer", "mode", 2], b"RuntimeError: full probe: boom"),
        ("plant", ["Real", "u[1]", "nan"], b"u[1]: = nan is not finite"),
    ],
)
def test_a_non_utf8_instance_name_works_and_is_kept_for_the_host(
    probe_fmus, paper_fmus, tmp_path, model, fail, phrase
):
    fmu = paper_fmus["plant"] if model == "plant" else probe_fmus["GwFull"]
    report = _misuse(fmu, "non_utf8_name", tmp_path, fail=fail)
    steps = ("SetupExperiment", "EnterInitializationMode", "ExitInitializationMode", "DoStep")
    assert [report[c] for c in steps] == [0, 0, 0, 0]
    assert report["failing_step"] == 3
    name = bytes.fromhex(report["name_hex"])
    assert report["names"] == [name.hex()]  # the logger got the host's own bytes
    # The model's message names the instance with the host's bytes too (surrogateescape).
    errors = [bytes.fromhex(m) for m in report["error_hex"]]
    assert any(m.startswith(name + b": fmi2DoStep") and phrase in m for m in errors), errors


@pytest.mark.parametrize("case", ["get_boolean", "set_boolean"])
def test_booleans_on_a_model_without_booleans_are_an_error(paper_fmus, tmp_path, case):
    report = _misuse(paper_fmus["plant"], case, tmp_path, vr=1)
    call = "fmi2GetBoolean" if case == "get_boolean" else "fmi2SetBoolean"
    # value reference 1 is a Real: the model names it and its type.
    _error(report["result"], f"{call}: ", "is a Real variable, not Boolean")


def test_a_boolean_of_an_unknown_value_reference_is_an_error(paper_fmus, tmp_path):
    report = _misuse(paper_fmus["plant"], "get_boolean", tmp_path, vr=999999)
    _error(
        report["result"],
        "fmi2GetBoolean: value reference 999999: does not exist (this FMU's are 0..",
    )


def test_a_non_utf8_set_string_is_an_error(paper_fmus, tmp_path):
    report = _misuse(
        paper_fmus["plant"],
        "set_string_non_utf8",
        tmp_path,
        variable="delay_profile",
        good="constant",
    )
    _error(report["bad"], "fmi2SetString", "value[0]", "is not valid UTF-8")
    assert report["reset"] == 0
    _error(report["null"], "fmi2SetString", "value[0]", "is NULL")
    assert report["good"] == [0, []]


@pytest.mark.parametrize("model", ["GwFull", "plant"])
def test_bad_bytes_to_deserialize_are_an_error(probe_fmus, paper_fmus, tmp_path, model):
    fmu = paper_fmus["plant"] if model == "plant" else probe_fmus["GwFull"]
    report = _misuse(fmu, "bad_deserialize", tmp_path)
    _error(report["empty"], "fmi2DeSerializeFMUstate", "0 bytes are not a serialized FMU state")
    _error(report["short"], "fmi2DeSerializeFMUstate", "too short")
    _error(report["garbage"], "fmi2DeSerializeFMUstate", "no header")
    _error(report["truncated"], "fmi2DeSerializeFMUstate", "truncated")
    _error(report["header_only"], "fmi2DeSerializeFMUstate", "truncated")
    assert report["good"][0] == 0, report["good"]
    if model == "GwFull":
        # pythonfmu's own reader (json) raises: the exception is the error.
        _error(report["corrupt"], "fmi2DeSerializeFMUstate: UnicodeDecodeError")
    else:
        # TableSlave refuses bytes its reader cannot read when they are deserialized.
        _error(
            report["corrupt"], "fmi2DeSerializeFMUstate", "the serialized FMU state is unreadable"
        )
        assert "corrupt_set" not in report  # no state was made
