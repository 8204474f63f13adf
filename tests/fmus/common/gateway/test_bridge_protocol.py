"""The bridge's side of the protocol: fast paths, strings, derivatives, reset, threads, leaks."""

from __future__ import annotations

import pytest
from gwtools import extract, run_driver, run_script


@pytest.fixture(scope="module")
def protocol(probe_fmus, tmp_path_factory) -> dict:
    spec = {"fast": str(probe_fmus["GwFast"]), "full": str(probe_fmus["GwFull"])}
    return run_driver("protocol", spec, tmp_path_factory.mktemp("protocol"))


def test_fast_paths_get_memoryviews_of_the_hosts_arrays(protocol):
    assert protocol["set"] == [0, []] and protocol["step"] == [0, []]
    assert protocol["seen_set"] == "vrs:memoryview:I:True:3 values:memoryview:d:True:3"
    assert protocol["get"] == [0, []]
    assert protocol["y"] == [15.0, -20.0, 2.5]
    assert protocol["seen_get"] == "vrs:memoryview:I:True:3 out:memoryview:d:False:3"


IO_KINDS = ("good", "float32", "int64", "lengths", "strided", "readonly", "list", "raises")


@pytest.fixture(scope="module")
def io(probe_fmus, tmp_path_factory) -> dict:
    spec = {"io": str(probe_fmus["GwIo"]), "kinds": list(IO_KINDS)}
    return run_driver("io", spec, tmp_path_factory.mktemp("io"))


def test_the_models_io_buffers_carry_the_calls_that_fit_them(io):
    """With io_buffers() of 3, calls of up to 3 references go through them; a longer one,
    or derivatives of another order, take the views and lists; every value is right."""
    seen = io["good"]
    assert seen["set"] == seen["rates"] == seen["rates2"] == seen["get"] == seen["get5"] == 0
    assert seen["set_path"] == "io set 3" and seen["get_path"] == "io get 3"
    assert seen["rates_path"] == "io rates 2" and seen["rates2_path"] == "lists rates 1"
    # y = 10 u + u̇ (u̇0 was set to 9 last, by the order-2 call's list path)
    assert seen["y"] == [15.0 + 9.0, -20.0 + 0.25, 2.5]
    assert seen["get5_path"] == "views get 5" and seen["y5"] == [2.5, 24.0, -19.75, 24.0, 2.5]
    assert seen["set0"] == 0


@pytest.mark.parametrize("kind", [k for k in IO_KINDS if k != "good"])
def test_buffers_the_bridge_cannot_use_leave_the_views(io, kind):
    """Buffers of another item type, of unequal lengths, not contiguous, read-only, not a
    tuple, or an io_buffers() that raises: the bridge takes none, and the views serve."""
    seen = io[kind]
    assert seen["set"] == seen["get"] == 0, seen
    assert seen["set_path"] == "views set 3" and seen["get_path"] == "views get 3"
    assert seen["rates_path"] == "lists rates 2"
    assert seen["y"] == [15.0 + 9.0, -20.0 + 0.25, 2.5]


def test_a_view_kept_by_the_model_is_released_after_the_call(protocol):
    assert protocol["seen_step"] == "kept view released"


def test_derivatives_without_the_models_methods_are_errors(protocol):
    status, messages = protocol["fast_input_derivatives"]
    assert status == 3 and any("does not accept input derivatives" in m for m in messages)
    status, messages = protocol["fast_output_derivatives"]
    assert status == 3 and any("no output derivatives" in m for m in messages)
    assert protocol["full_output_derivatives"] == [0, []]


def test_strings_round_trip_as_utf8_and_share_one_buffer_per_call(protocol):
    assert protocol["set_utf8"] == [0, []] and protocol["get_two"] == [0, []]
    assert protocol["strings"] == ["café ☕ 100%s"] * 2
    assert protocol["strings_same_buffer"]


def test_reset_makes_a_new_model_object(protocol):
    assert protocol["reset"] == [0, []]
    assert protocol["k_after_reset"] == 0  # was set to 5 before fmi2Reset


def test_messages_of_any_length_reach_the_host_whole(probe_fmus, script_host, tmp_path):
    """A long exception text and a long instance name, in a C host (fmpy's logger proxy itself
    cuts messages at 2 KiB)."""
    unzipped = extract(probe_fmus["GwFull"], tmp_path / "fmu")
    mode = str(unzipped[3]["mode"])
    name = "n" * 5000
    steps = ["setup", "enter", "exit", "seti", mode, "3", "step", "0", "0.1"]
    res = run_script(script_host, unzipped, ["inst", name, *steps, "step", "0", "0.1", "free"])
    out = res.stdout.decode()
    assert res.returncode == 0, out[-3000:]
    long_text = f"LOG 3 {name}: fmi2DoStep: ValueError: long " + "x" * 6000 + " end"
    assert long_text in out
    assert f"LOG 3 {name}: fmi2DoStep is not allowed in state Error" in out


def test_calls_from_other_threads(protocol):
    assert protocol["threaded"] == [0, 0, 0, 0]


def test_instances_leave_nothing_behind(probe_fmus, paper_fmus, tmp_path):
    """sys.path, the model classes and objects after many instantiations (one extraction)."""
    fmus = [str(paper_fmus["plant"]), str(paper_fmus["agents"]), str(probe_fmus["GwFull"])]
    spec = {"fmus": fmus, "n": 40, "warmup": 2, "steps": 2, "fresh": False}
    report = run_driver(
        "cycles", {**spec, "classes": ["DpsPlant", "DpsAgents", "GwFull"]}, tmp_path
    )
    assert report["sys_path_growth"] == 0
    assert report["classes"] == 3  # one class per model, imported once
    assert report["instances"] == 0  # every model object is gone after fmi2FreeInstance


def test_fresh_extractions_leave_no_sys_path_entries(paper_fmus, tmp_path):
    spec = {"fmus": [str(paper_fmus["agents"])], "n": 10, "warmup": 1, "steps": 1, "fresh": True}
    report = run_driver("cycles", {**spec, "classes": ["DpsAgents"]}, tmp_path)
    assert report["sys_path_growth"] == 0
    assert report["classes"] == 1 and report["instances"] == 0
