"""Tests for the FMU runtime (gateway + bridge) that orchestrator.fmu.gateway installs into pythonfmu FMUs.

Everything that loads an FMU binary runs in a subprocess (this file executed as a
script, see ``_run_scenario``), so a segfault fails one test instead of killing pytest.
"""

from __future__ import annotations

import ctypes
import json
import shutil
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

from orchestrator.fmu.gateway import GatewayBuildError, install_gateway

if TYPE_CHECKING:
    from collections.abc import Callable

MODULE_NAME = "gw_probe_slave"
MODEL_IDENTIFIER = "GwProbe"
BRIDGE_ARCNAME = "binaries/linux64/dps/libdps_pybridge.so"
OUTER_ARCNAME = f"binaries/linux64/{MODEL_IDENTIFIER}.so"
PYTHON_ARCNAME = "resources/dps_python.txt"

MODE_NORMAL = 0
MODE_ERROR_IN_INIT = 1
MODE_ERROR_IN_STEP = 2
MODE_WARNING_IN_INIT = 3
MODE_FORMAT_CHARS = 4
MODE_RAISE_IN_STEP = 5
MODE_RAISE_IN_INIT = 6

FORMAT_TEXT = "format probe %s %n %d %x %%"

SLAVE_SOURCE = textwrap.dedent(
    f'''
    """Probe model for the gateway tests."""

    from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
    from pythonfmu.enums import Fmi2Status

    # gwprobes.DECLARE


    class {MODEL_IDENTIFIER}(Fmi2Slave):
        """Doubles its input; ``mode`` selects a misbehaviour."""

        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.u = 1.0
            self.y = 0.0
            self.steps = 0
            self.mode = 0
            self.register_variable(Real("u", causality=Fmi2Causality.input))
            self.register_variable(output(Real, "y"))
            self.register_variable(output(Integer, "steps", variability=Fmi2Variability.discrete))
            self.register_variable(tunable(Integer, "mode"))

        def exit_initialization_mode(self):
            self.log("probe: exit_initialization_mode")
            if self.mode == {MODE_ERROR_IN_INIT}:
                self.log("probe: bad parameter mode", Fmi2Status.error)
            elif self.mode == {MODE_WARNING_IN_INIT}:
                self.log("probe: suspicious parameter", Fmi2Status.warning)
            elif self.mode == {MODE_FORMAT_CHARS}:
                self.log("ok {FORMAT_TEXT}")
                self.log("warn {FORMAT_TEXT}", Fmi2Status.warning)
            elif self.mode == {MODE_RAISE_IN_INIT}:
                raise ValueError("probe boom in exit_initialization_mode")
            return True

        def do_step(self, current_time, step_size):
            self.y = 2.0 * self.u
            self.steps += 1
            if self.mode == {MODE_ERROR_IN_STEP}:
                self.log("probe: NaN input", Fmi2Status.error)
                return False
            if self.mode == {MODE_RAISE_IN_STEP}:
                raise RuntimeError("probe boom in do_step")
            return True
    '''
)


# --------------------------------------------------------------------------- scenario runner
# Runs in a fresh interpreter: ``python test_gateway.py '<json>'`` prints one JSON line.


def _log_collector(report: dict) -> Callable[[int, bytes, int, bytes, bytes], None]:
    """Return an FMI logger callback that appends each message to ``report["logs"]``."""

    def log(env: int, instance_name: bytes, status: int, category: bytes, message: bytes) -> None:
        report["logs"].append(
            {
                "instance": (instance_name or b"").decode("utf-8", "replace"),
                "status": status,
                "category": (category or b"").decode("utf-8", "replace"),
                "message": (message or b"").decode("utf-8", "replace"),
            }
        )

    return log


def _scenario(spec: dict) -> dict:
    """Load the FMU described by ``spec`` through fmpy and report statuses, outputs and logs."""
    from fmpy import calloc, extract, free, read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import (
        FMU2Slave,
        fmi2CallbackAllocateMemoryTYPE,
        fmi2CallbackFreeMemoryTYPE,
        fmi2CallbackFunctions,
        fmi2CallbackLoggerTYPE,
    )
    from fmpy.logging import addLoggerProxy

    report: dict = {"logs": [], "calls": {}}
    if spec.get("simulate"):
        return _simulate(spec, report)
    unzip = Path(spec["unzip"])
    extract(spec["fmu"], unzipdir=unzip)
    for relative in spec.get("delete", []):
        (unzip / relative).unlink()
    for relative, text in spec.get("replace", {}).items():
        (unzip / relative).write_bytes(text.encode("latin-1"))
    md = read_model_description(spec["fmu"])
    vr = {v.name: v.valueReference for v in md.modelVariables}

    callbacks = fmi2CallbackFunctions()
    if not spec.get("no_logger"):
        callbacks.logger = fmi2CallbackLoggerTYPE(_log_collector(report))
        addLoggerProxy(ctypes.byref(callbacks))  # native proxy: printf-formats, then calls ours
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)

    slave = FMU2Slave(
        guid=md.guid,
        unzipDirectory=str(unzip),
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName="probe",
    )

    def status(name: str, function: Callable[..., object], *args: object) -> int:
        try:
            result = function(*args)
            code = 0 if result is None else int(result)
        except FMICallException as exc:
            code = exc.status
        report["calls"][name] = code
        return code

    report["version"] = slave.getVersion()
    report["platform"] = slave.getTypesPlatform()
    if spec.get("null_checks"):
        report["null_component"] = {
            "doStep": status("null_doStep", slave.fmi2DoStep, None, 0.0, 1.0, 1),
            "exitInit": status("null_exitInit", slave.fmi2ExitInitializationMode, None),
            "setDebugLogging": status("null_setDebug", slave.fmi2SetDebugLogging, None, 1, 0, None),
        }
        slave.fmi2FreeInstance(None)

    resources = unzip / "resources"
    locations = {
        "as_uri": resources.as_uri(),
        "single_slash": "file:" + str(resources),
        "localhost": "file://localhost" + str(resources),
        "plain": str(resources),
        "missing": (unzip / "no-such-dir").as_uri(),
        "null": None,
    }
    location = locations[spec.get("uri", "as_uri")]
    report["location"] = location
    slave.callbacks = callbacks
    slave.component = slave.fmi2Instantiate(
        b"probe",
        1,
        md.guid.encode(),
        None if location is None else location.encode(),
        ctypes.byref(callbacks),
        0,
        1 if spec.get("logging_on", True) else 0,
    )
    report["instantiated"] = bool(slave.component)
    if not slave.component:
        return report

    c = slave.component
    if "debug_categories" in spec:
        categories = [name.encode() for name in spec["debug_categories"]]
        array = (ctypes.c_char_p * max(len(categories), 1))(*categories)
        on = 1 if spec.get("debug_on", True) else 0
        status("setDebugLogging", slave.fmi2SetDebugLogging, c, on, len(categories), array)

    def run() -> None:
        if status("setupExperiment", slave.fmi2SetupExperiment, c, 0, 0.0, 0.0, 0, 0.0) > 2:
            return
        if status("enterInit", slave.fmi2EnterInitializationMode, c) > 2:
            return
        slave.setInteger([vr["mode"]], [spec.get("mode", MODE_NORMAL)])
        if status("exitInit", slave.fmi2ExitInitializationMode, c) > 2:
            return
        slave.setReal([vr["u"]], [3.0])
        if status("doStep", slave.fmi2DoStep, c, 0.0, 0.5, 1) > 2:
            return
        report["y"] = slave.getReal([vr["y"]])[0]
        report["steps"] = slave.getInteger([vr["steps"]])[0]
        if spec.get("state"):
            state = slave.getFMUstate()
            serialized = slave.serializeFMUstate(state)
            status("doStep2", slave.fmi2DoStep, c, 0.5, 0.5, 0)
            report["steps_after_second_step"] = slave.getInteger([vr["steps"]])[0]
            status("setFMUstate", slave.fmi2SetFMUstate, c, state)
            report["steps_after_restore"] = slave.getInteger([vr["steps"]])[0]
            slave.freeFMUstate(state)
            restored = slave.deSerializeFMUstate(serialized)
            status("doStep3", slave.fmi2DoStep, c, 0.5, 0.5, 0)
            status("setFMUstate2", slave.fmi2SetFMUstate, c, restored)
            report["steps_after_deserialize"] = slave.getInteger([vr["steps"]])[0]
            slave.freeFMUstate(restored)
        status("terminate", slave.fmi2Terminate, c)

    run()
    slave.fmi2FreeInstance(c)  # allowed in every state, also after an error
    report["freed"] = True
    return report


def _simulate(spec: dict, report: dict) -> dict:
    """Run the FMU end to end with ``fmpy.simulate_fmu`` and report the final output."""
    from fmpy import simulate_fmu

    result = simulate_fmu(
        spec["fmu"],
        stop_time=1.0,
        output_interval=0.25,
        start_values={"u": 2.5},
        output=["y", "steps"],
        debug_logging=True,
        logger=_log_collector(report),
    )
    report["y"] = float(result["y"][-1])
    report["steps"] = int(result["steps"][-1])
    return report


def _run_scenario(tmp_path: Path, fmu: Path, spec: dict[str, object]) -> dict:
    """Run ``_scenario`` in a subprocess; fail (not crash) on a signal or non-zero exit."""
    # Imported here: the scenario process runs this file without the tests' folders on its path.
    from gwtools import run_json_script

    spec = {"unzip": str(tmp_path / "unzipped"), **spec, "fmu": str(fmu)}
    return run_json_script(Path(__file__), [json.dumps(spec)], tmp_path, 60, f"scenario {spec}")


def _messages(report: dict, status: int | None = None) -> list[str]:
    """Return the logged messages, optionally only those with ``status``."""
    return [e["message"] for e in report["logs"] if status is None or e["status"] == status]


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="session")
def raw_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Build the probe FMU with plain pythonfmu (no gateway) once per session."""
    from gwprobes import build_pythonfmu

    return build_pythonfmu(
        SLAVE_SOURCE,
        MODULE_NAME,
        tmp_path_factory.mktemp("probe_src"),
        tmp_path_factory.mktemp("probe_raw") / f"{MODEL_IDENTIFIER}.fmu",
        canGetAndSetFMUstate=True,
        canSerializeFMUstate=True,
    )


@pytest.fixture(scope="session")
def gateway_fmu(raw_fmu: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The probe FMU with the gateway installed (session-wide, read-only)."""
    fmu = tmp_path_factory.mktemp("probe_gw") / raw_fmu.name
    shutil.copy2(raw_fmu, fmu)
    install_gateway(fmu)
    return fmu


# --------------------------------------------------------------------------- installation


def test_install_layout_and_idempotence(raw_fmu: Path, tmp_path: Path) -> None:
    fmu = tmp_path / raw_fmu.name
    shutil.copy2(raw_fmu, fmu)
    with zipfile.ZipFile(raw_fmu) as z:
        original = {i.filename: z.read(i) for i in z.infolist()}
    pythonfmu_binaries = {n for n in original if n.startswith("binaries/")}
    assert OUTER_ARCNAME in pythonfmu_binaries and len(pythonfmu_binaries) > 1  # win64 too

    install_gateway(fmu)
    install_gateway(fmu)  # must rebuild the runtime, not wrap it in itself

    with zipfile.ZipFile(fmu) as z:
        installed = {i.filename: z.read(i) for i in z.infolist()}
        assert z.testzip() is None
    # pythonfmu's binaries are gone on every platform: the gateway and the bridge are the runtime.
    binaries = {n for n in installed if n.startswith("binaries/")}
    assert binaries == {OUTER_ARCNAME, BRIDGE_ARCNAME}
    assert set(installed) == (set(original) - pythonfmu_binaries) | binaries | {PYTHON_ARCNAME}
    for data in original.values():
        if len(data) > 1000:
            assert data not in (installed[OUTER_ARCNAME], installed[BRIDGE_ARCNAME])
    assert b"FMI2_DPS_GATEWAY_V2" in installed[OUTER_ARCNAME]
    for name, data in original.items():
        if name not in pythonfmu_binaries:
            assert installed[name] == data, name
    version = f"{sys.version_info.major}.{sys.version_info.minor}"
    assert f"version={version}\n" in installed[PYTHON_ARCNAME].decode()
    assert [p.name for p in tmp_path.iterdir()] == [fmu.name]  # no temp files left behind


def _inspect_library(fmu: Path, arcname: str, folder: Path, *command: str) -> str:
    """The output of COMMAND on the FMU's library `arcname`, copied into folder."""
    library = folder / Path(arcname).name
    with zipfile.ZipFile(fmu) as z:
        library.write_bytes(z.read(arcname))
    return subprocess.run(
        [*command, str(library)], capture_output=True, text=True, check=True
    ).stdout


def _exported(fmu: Path, arcname: str, folder: Path) -> set[str]:
    """The symbols the FMU's library `arcname` defines for the dynamic linker (nm -D)."""
    out = _inspect_library(fmu, arcname, folder, "nm", "-D", "--defined-only")
    return {line.split()[-1] for line in out.splitlines() if line.strip()}


@pytest.mark.skipif(shutil.which("readelf") is None, reason="readelf not available")
def test_neither_library_needs_libpython(gateway_fmu: Path, tmp_path: Path) -> None:
    for arcname in (OUTER_ARCNAME, BRIDGE_ARCNAME):
        dynamic = _inspect_library(gateway_fmu, arcname, tmp_path, "readelf", "-d")
        needed = [line for line in dynamic.splitlines() if "(NEEDED)" in line]
        assert needed and not [line for line in needed if "libpython" in line], needed


@pytest.mark.skipif(shutil.which("nm") is None, reason="nm not available")
def test_gateway_exports_only_fmi2_functions(gateway_fmu: Path, tmp_path: Path) -> None:
    exported = _exported(gateway_fmu, OUTER_ARCNAME, tmp_path)
    expected = {
        "fmi2GetTypesPlatform", "fmi2GetVersion", "fmi2SetDebugLogging", "fmi2Instantiate",
        "fmi2FreeInstance", "fmi2SetupExperiment", "fmi2EnterInitializationMode",
        "fmi2ExitInitializationMode", "fmi2Terminate", "fmi2Reset", "fmi2GetReal",
        "fmi2GetInteger", "fmi2GetBoolean", "fmi2GetString", "fmi2SetReal", "fmi2SetInteger",
        "fmi2SetBoolean", "fmi2SetString", "fmi2GetFMUstate", "fmi2SetFMUstate",
        "fmi2FreeFMUstate", "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate",
        "fmi2DeSerializeFMUstate", "fmi2GetDirectionalDerivative", "fmi2SetRealInputDerivatives",
        "fmi2GetRealOutputDerivatives", "fmi2DoStep", "fmi2CancelStep", "fmi2GetStatus",
        "fmi2GetRealStatus", "fmi2GetIntegerStatus", "fmi2GetBooleanStatus", "fmi2GetStringStatus",
    }  # fmt: skip
    assert exported == expected
    assert _exported(gateway_fmu, BRIDGE_ARCNAME, tmp_path) == {"dps_bridge_api"}


def test_missing_compiler_raises(raw_fmu: Path, tmp_path: Path) -> None:
    fmu = tmp_path / raw_fmu.name
    shutil.copy2(raw_fmu, fmu)
    with pytest.raises(GatewayBuildError, match="not found"):
        install_gateway(fmu, cc="no-such-compiler-xyz")
    assert fmu.read_bytes() == raw_fmu.read_bytes()


def test_the_bridge_is_cached_per_python_and_rebuilt_for_another(monkeypatch) -> None:
    from orchestrator.fmu import gateway

    monkeypatch.setattr(gateway, "_build_cache", {})
    first = gateway.build_bridge()
    assert gateway.build_bridge() is first  # same sources, flags, headers, Python: cached
    monkeypatch.setattr(sys, "version", sys.version + " (another build)")
    gateway.build_bridge()
    assert len(gateway._build_cache) == 2  # the Python is part of the key
    gateway.build_gateway()
    monkeypatch.setattr(gateway, "CFLAGS", (*gateway.CFLAGS, "-DDPS_KEY_PROBE"))
    gateway.build_gateway()
    assert len(gateway._build_cache) == 4  # so are the flags


def test_missing_python_headers_are_a_clear_error(raw_fmu, tmp_path, monkeypatch) -> None:
    import sysconfig

    from orchestrator.fmu import gateway

    monkeypatch.setattr(gateway, "_build_cache", {})
    paths = dict(sysconfig.get_paths(), include=str(tmp_path / "no-headers"))
    monkeypatch.setattr(sysconfig, "get_paths", lambda: paths)
    fmu = tmp_path / raw_fmu.name
    shutil.copy2(raw_fmu, fmu)
    with pytest.raises(GatewayBuildError, match=r"C headers are missing .*Python\.h"):
        install_gateway(fmu)
    assert fmu.read_bytes() == raw_fmu.read_bytes()


def test_compiler_failure_reports_stderr_and_leaves_fmu_alone(
    raw_fmu: Path, tmp_path: Path
) -> None:
    fmu = tmp_path / raw_fmu.name
    shutil.copy2(raw_fmu, fmu)
    fake_cc = tmp_path / "fake-cc"
    fake_cc.write_text("#!/bin/sh\necho 'fake compiler exploded' >&2\nexit 1\n")
    fake_cc.chmod(0o755)
    with pytest.raises(GatewayBuildError, match="fake compiler exploded"):
        install_gateway(fmu, cc=str(fake_cc))
    assert fmu.read_bytes() == raw_fmu.read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([fmu.name, fake_cc.name])


def test_fmu_without_a_python_module_is_refused(raw_fmu: Path, tmp_path: Path) -> None:
    fmu = tmp_path / "nomodule.fmu"
    with zipfile.ZipFile(raw_fmu) as src, zipfile.ZipFile(fmu, "w") as dst:
        for info in src.infolist():
            if info.filename != "resources/slavemodule.txt":
                dst.writestr(info, src.read(info))
    before = fmu.read_bytes()
    with pytest.raises(GatewayBuildError, match="not a pythonfmu FMU"):
        install_gateway(fmu)
    assert fmu.read_bytes() == before


def test_fmu_without_any_binary_gets_the_runtime(raw_fmu: Path, tmp_path: Path) -> None:
    fmu = tmp_path / raw_fmu.name
    with zipfile.ZipFile(raw_fmu) as src, zipfile.ZipFile(fmu, "w") as dst:
        for info in src.infolist():
            if not info.filename.startswith("binaries/"):
                dst.writestr(info, src.read(info))
    install_gateway(fmu)
    report = _run_scenario(tmp_path, fmu, {"mode": MODE_NORMAL})
    assert report["instantiated"] and report["y"] == 6.0


def test_validate_fmu_has_no_problems(gateway_fmu: Path) -> None:
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(gateway_fmu)) == []


# --------------------------------------------------------------------------- runtime behaviour


def test_normal_run_is_ok_and_correct(gateway_fmu: Path, tmp_path: Path) -> None:
    report = _run_scenario(tmp_path, gateway_fmu, {"mode": MODE_NORMAL, "state": True})
    assert report["instantiated"]
    assert report["version"] == "2.0"
    assert report["platform"] == "default"
    assert {k: v for k, v in report["calls"].items() if not k.startswith("null_")} == {
        "setupExperiment": 0,
        "enterInit": 0,
        "exitInit": 0,
        "doStep": 0,
        "doStep2": 0,
        "setFMUstate": 0,
        "doStep3": 0,
        "setFMUstate2": 0,
        "terminate": 0,
    }
    assert report["y"] == 6.0
    assert report["steps"] == 1
    assert report["steps_after_second_step"] == 2
    assert report["steps_after_restore"] == 1  # FMU state pointers pass through
    assert report["steps_after_deserialize"] == 1
    assert report.get("freed")
    # debug logging on: the OK message is forwarded, under the host's instance name
    assert "probe: exit_initialization_mode" in _messages(report, 0)
    assert {e["instance"] for e in report["logs"]} == {"probe"}


def test_simulate_fmu_end_to_end(gateway_fmu: Path, tmp_path: Path) -> None:
    report = _run_scenario(tmp_path, gateway_fmu, {"simulate": True})
    assert report["y"] == 5.0
    assert report["steps"] == 4
    assert "probe: exit_initialization_mode" in _messages(report, 0)


@pytest.mark.parametrize(
    ("debug_on", "categories", "ok_forwarded"),
    [
        (True, [], True),
        (True, ["logAll"], True),
        (True, ["logStatusError"], False),
        (False, [], False),
    ],
)
def test_set_debug_logging_filters_ok_messages_only(
    gateway_fmu: Path, tmp_path: Path, debug_on: bool, categories: list[str], ok_forwarded: bool
) -> None:
    report = _run_scenario(
        tmp_path,
        gateway_fmu,
        {
            "mode": MODE_ERROR_IN_INIT,
            "logging_on": not debug_on,
            "debug_on": debug_on,
            "debug_categories": categories,
        },
    )
    assert report["calls"]["setDebugLogging"] == 0
    assert ("probe: exit_initialization_mode" in _messages(report, 0)) is ok_forwarded
    assert "probe: bad parameter mode" in _messages(report, 3)  # errors are never filtered


def test_null_component_gives_error(gateway_fmu: Path, tmp_path: Path) -> None:
    report = _run_scenario(tmp_path, gateway_fmu, {"mode": MODE_NORMAL, "null_checks": True})
    assert report["null_component"] == {"doStep": 3, "exitInit": 3, "setDebugLogging": 3}


def test_logged_error_in_exit_init_gives_fmi2_error(gateway_fmu: Path, tmp_path: Path) -> None:
    report = _run_scenario(tmp_path, gateway_fmu, {"mode": MODE_ERROR_IN_INIT})
    assert report["calls"]["exitInit"] == 3
    assert "probe: bad parameter mode" in _messages(report, 3)
    assert report.get("freed")


def test_logged_error_in_do_step_returning_false_gives_fmi2_error(
    gateway_fmu: Path, tmp_path: Path
) -> None:
    report = _run_scenario(tmp_path, gateway_fmu, {"mode": MODE_ERROR_IN_STEP})
    assert report["calls"]["exitInit"] == 0
    assert report["calls"]["doStep"] == 3  # pythonfmu alone says fmi2Discard (2)
    assert "probe: NaN input" in _messages(report, 3)


def test_logged_warning_gives_fmi2_warning(gateway_fmu: Path, tmp_path: Path) -> None:
    report = _run_scenario(tmp_path, gateway_fmu, {"mode": MODE_WARNING_IN_INIT})
    assert report["calls"]["exitInit"] == 1
    assert report["calls"]["doStep"] == 0  # the worst status is reset for every call
    assert report["y"] == 6.0
    assert "probe: suspicious parameter" in _messages(report, 1)


def test_errors_reach_host_with_debug_logging_off(gateway_fmu: Path, tmp_path: Path) -> None:
    report = _run_scenario(tmp_path, gateway_fmu, {"mode": MODE_ERROR_IN_INIT, "logging_on": False})
    assert report["calls"]["exitInit"] == 3
    assert "probe: bad parameter mode" in _messages(report, 3)
    assert _messages(report, 0) == []  # OK messages need debug logging


def test_null_host_logger_does_not_crash(gateway_fmu: Path, tmp_path: Path) -> None:
    report = _run_scenario(tmp_path, gateway_fmu, {"mode": MODE_ERROR_IN_INIT, "no_logger": True})
    assert report["calls"]["exitInit"] == 3
    assert report["logs"] == []


def test_format_characters_reach_host_verbatim(gateway_fmu: Path, tmp_path: Path) -> None:
    report = _run_scenario(tmp_path, gateway_fmu, {"mode": MODE_FORMAT_CHARS})
    assert report["calls"]["exitInit"] == 1
    assert f"ok {FORMAT_TEXT}" in _messages(report, 0)
    assert f"warn {FORMAT_TEXT}" in _messages(report, 1)


@pytest.mark.parametrize("uri", ["single_slash", "localhost", "plain"])
def test_resource_uri_variants(gateway_fmu: Path, tmp_path: Path, uri: str) -> None:
    report = _run_scenario(tmp_path, gateway_fmu, {"uri": uri})
    assert report["instantiated"], report
    assert report["calls"]["doStep"] == 0
    assert report["y"] == 6.0


def test_unzip_dir_with_space_and_hash(gateway_fmu: Path, tmp_path: Path) -> None:
    unzip = tmp_path / "dir with space#and hash"
    report = _run_scenario(tmp_path, gateway_fmu, {"unzip": str(unzip), "uri": "as_uri"})
    assert "%20" in report["location"] and "%23" in report["location"]
    assert report["instantiated"], report
    assert report["calls"]["doStep"] == 0
    assert report["y"] == 6.0


@pytest.mark.parametrize("uri", ["missing", "null"])
def test_bad_resource_location_fails_cleanly(gateway_fmu: Path, tmp_path: Path, uri: str) -> None:
    report = _run_scenario(tmp_path, gateway_fmu, {"uri": uri})
    assert not report["instantiated"]
    errors = _messages(report, 3)
    assert any("fmi2Instantiate:" in m and "resource" in m.lower() for m in errors), report


@pytest.mark.parametrize(
    ("change", "phrase"),
    [
        ({"delete": [BRIDGE_ARCNAME]}, "No such file"),
        ({"replace": {BRIDGE_ARCNAME: "not an ELF file " * 64}}, "invalid ELF header"),
    ],
)
def test_missing_or_broken_bridge_is_a_clear_error(
    gateway_fmu: Path, tmp_path: Path, change: dict, phrase: str
) -> None:
    report = _run_scenario(tmp_path, gateway_fmu, change)
    assert report["version"] == "2.0"  # answered without loading anything
    assert not report["instantiated"]
    errors = _messages(report, 3)
    assert any(
        "fmi2Instantiate" in m and "Python bridge" in m and BRIDGE_ARCNAME in m and phrase in m
        for m in errors
    ), report
    assert _messages(report, 4) == []  # an error, not fatal


def test_uncaught_exception_in_do_step_is_an_error(gateway_fmu: Path, tmp_path: Path) -> None:
    report = _run_scenario(tmp_path, gateway_fmu, {"mode": MODE_RAISE_IN_STEP, "logging_on": False})
    assert report["calls"]["doStep"] == 3
    errors = _messages(report, 3)
    assert any(
        m.startswith("probe: fmi2DoStep: RuntimeError: probe boom in do_step") for m in errors
    )
    # a short traceback names the model's own line
    assert any(f"{MODULE_NAME}.py" in m and "raise RuntimeError" in m for m in errors), errors
    assert report.get("freed")


def test_uncaught_exception_in_exit_init_is_an_error(gateway_fmu: Path, tmp_path: Path) -> None:
    report = _run_scenario(tmp_path, gateway_fmu, {"mode": MODE_RAISE_IN_INIT, "logging_on": False})
    assert report["calls"]["exitInit"] == 3
    errors = _messages(report, 3)
    want = "probe: fmi2ExitInitializationMode: ValueError: probe boom in exit_initialization_mode"
    assert any(m.startswith(want) for m in errors), report
    assert _messages(report, 4) == []


def test_another_python_version_is_refused_in_a_python_host(
    gateway_fmu: Path, tmp_path: Path
) -> None:
    """The FMU says it was built for 3.99: this process's Python cannot run it, and says so."""
    here = f"{sys.version_info.major}.{sys.version_info.minor}"
    report = _run_scenario(
        tmp_path, gateway_fmu, {"replace": {PYTHON_ARCNAME: "version=3.99\nstandalone=0\n"}}
    )
    assert not report["instantiated"]
    errors = _messages(report, 3)
    assert any("built for Python 3.99" in m and f"runs Python {here}" in m for m in errors), report


if __name__ == "__main__":
    print(json.dumps(_scenario(json.loads(sys.argv[1]))))
