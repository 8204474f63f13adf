"""Scenarios the runtime tests run in a fresh interpreter: ``python gwdriver.py SCENARIO JSON``.

Each prints one JSON line with what it observed; the tests assert on it (and on the exit code,
so that a crash fails one test instead of the session). FMI calls go through fmpy's raw
ctypes functions, so any argument — a freed pointer included — reaches the FMU as given.
"""

from __future__ import annotations

import gc
import json
import os
import shutil
import sys
import tempfile
from ctypes import (
    byref,
    c_char_p,
    c_double,
    c_int,
    c_size_t,
    c_uint,
    c_void_p,
    create_string_buffer,
)
from pathlib import Path

_DESCRIPTIONS: dict = {}


class Host:
    """One extraction of an FMU, loaded with fmpy; every logged message is kept."""

    def __init__(self, fmu: str, unzip: str | None = None, extracted: bool = False) -> None:
        from fmpy import calloc, extract, free, read_model_description
        from fmpy.fmi2 import (
            FMU2Slave,
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )
        from fmpy.logging import addLoggerProxy

        self.unzip = Path(unzip or tempfile.mkdtemp(prefix="gwdriver_"))
        if not extracted:
            extract(fmu, unzipdir=str(self.unzip))
        if fmu not in _DESCRIPTIONS:  # fmpy validates it against the schema: read it once
            _DESCRIPTIONS[fmu] = read_model_description(fmu)
        self.md = _DESCRIPTIONS[fmu]
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.slave = FMU2Slave(
            guid=self.md.guid,
            unzipDirectory=str(self.unzip),
            modelIdentifier=self.md.coSimulation.modelIdentifier,
            instanceName="probe",
        )
        self.logs: list[dict] = []
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        addLoggerProxy(byref(self.callbacks))
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.uri = (self.unzip / "resources").as_uri().encode()

    def _log(self, env, name, status, category, message) -> None:
        self.logs.append(
            {
                "instance": (name or b"").hex(),
                "status": int(status),
                "message": (message or b"").decode("utf-8", "replace"),
                "message_hex": (message or b"").hex(),
            }
        )

    def instantiate(self, name: bytes = b"probe") -> int | None:
        return self.slave.fmi2Instantiate(
            name, 1, self.md.guid.encode(), self.uri, byref(self.callbacks), 0, 1
        )

    def call(self, function: str, *args) -> tuple[int, list[str]]:
        """(status, the messages logged during the call); fmpy's exception becomes the status."""
        from fmpy.fmi1 import FMICallException

        mark = len(self.logs)
        try:
            result = getattr(self.slave, "fmi2" + function)(*args)
            status = 0 if result is None else int(result)
        except FMICallException as exc:
            status = int(exc.status)
        return status, [m["message"] for m in self.logs[mark:]]

    def refs(self, *names: str):
        return (c_uint * len(names))(*(self.vr[n] for n in names))

    def free(self, c) -> None:
        self.slave.fmi2FreeInstance(c)

    def unload(self, remove: bool = True) -> None:
        """Unload the library (as fmpy's freeInstance does) and remove the extraction."""
        self.slave.freeLibrary()
        if remove:
            shutil.rmtree(self.unzip, ignore_errors=True)


# ----------------------------------------------------------------------------- state machine


def reach(host: Host, state: str):
    """A fresh GwFull instance in `state` ("Freed": a pointer that was freed)."""
    c = host.instantiate()
    assert c, host.logs
    steps = {
        "Instantiated": [],
        "InitializationMode": ["setup", "enter"],
        "StepComplete": ["setup", "enter", "exit"],
        "StepFailed": ["setup", "enter", "exit", "mode1", "step"],
        "Terminated": ["setup", "enter", "exit", "term"],
        "Error": ["setup", "enter", "exit", "mode2", "step"],
        "Freed": ["free"],
    }[state]
    for s in steps:
        if s == "setup":
            host.call("SetupExperiment", c, 0, 0.0, 0.0, 0, 0.0)
        elif s == "enter":
            host.call("EnterInitializationMode", c)
        elif s == "exit":
            host.call("ExitInitializationMode", c)
        elif s == "term":
            host.call("Terminate", c)
        elif s.startswith("mode"):
            host.call("SetInteger", c, host.refs("mode"), 1, (c_int * 1)(int(s[4:])))
        elif s == "step":
            host.call("DoStep", c, 0.0, 0.1, 1)
        elif s == "free":
            host.free(c)
    return c


def _state_of(host: Host, c) -> c_void_p:
    state = c_void_p()
    host.call("GetFMUstate", c, byref(state))
    return state


def _serialized(host: Host, c) -> bytes:
    state = _state_of(host, c)
    size = c_size_t()
    host.call("SerializedFMUstateSize", c, state, byref(size))
    buffer = create_string_buffer(size.value)
    host.call("SerializeFMUstate", c, state, buffer, size)
    host.call("FreeFMUstate", c, byref(state))
    return buffer.raw


def calls(host: Host):
    """Every FMI function with valid arguments: name → f(c) -> (status, messages)."""
    r = host.refs

    def with_state(function):
        def run(c):
            state = _state_of(host, c)
            return function(c, state)

        return run

    def serialize(c, state):
        size = c_size_t()
        host.call("SerializedFMUstateSize", c, state, byref(size))
        return host.call("SerializeFMUstate", c, state, create_string_buffer(size.value), size)

    def deserialize(c):
        data = _serialized(host, c)
        return host.call("DeSerializeFMUstate", c, data, len(data), byref(c_void_p()))

    def free_instance(c):
        host.free(c)
        return 0, []

    return {
        "SetDebugLogging": lambda c: host.call("SetDebugLogging", c, 1, 0, None),
        "SetupExperiment": lambda c: host.call("SetupExperiment", c, 0, 0.0, 0.0, 0, 0.0),
        "EnterInitializationMode": lambda c: host.call("EnterInitializationMode", c),
        "ExitInitializationMode": lambda c: host.call("ExitInitializationMode", c),
        "Terminate": lambda c: host.call("Terminate", c),
        "Reset": lambda c: host.call("Reset", c),
        "GetReal": lambda c: host.call("GetReal", c, r("y"), 1, (c_double * 1)()),
        "GetInteger": lambda c: host.call("GetInteger", c, r("k"), 1, (c_int * 1)()),
        "GetBoolean": lambda c: host.call("GetBoolean", c, r("flag"), 1, (c_int * 1)()),
        "GetString": lambda c: host.call("GetString", c, r("label"), 1, (c_char_p * 1)()),
        "SetReal": lambda c: host.call("SetReal", c, r("u"), 1, (c_double * 1)(1.5)),
        "SetInteger": lambda c: host.call("SetInteger", c, r("k"), 1, (c_int * 1)(7)),
        "SetBoolean": lambda c: host.call("SetBoolean", c, r("flag"), 1, (c_int * 1)(1)),
        "SetString": lambda c: host.call("SetString", c, r("label"), 1, (c_char_p * 1)(b"x")),
        "GetFMUstate": lambda c: host.call("GetFMUstate", c, byref(c_void_p())),
        "SetFMUstate": with_state(lambda c, s: host.call("SetFMUstate", c, s)),
        "FreeFMUstate": with_state(lambda c, s: host.call("FreeFMUstate", c, byref(s))),
        "SerializedFMUstateSize": with_state(
            lambda c, s: host.call("SerializedFMUstateSize", c, s, byref(c_size_t()))
        ),
        "SerializeFMUstate": with_state(serialize),
        "DeSerializeFMUstate": deserialize,
        "GetDirectionalDerivative": lambda c: host.call(
            "GetDirectionalDerivative",
            c,
            r("y"),
            1,
            r("u"),
            1,
            (c_double * 1)(1.0),
            (c_double * 1)(),
        ),
        "SetRealInputDerivatives": lambda c: host.call(
            "SetRealInputDerivatives", c, r("u"), 1, (c_int * 1)(1), (c_double * 1)(0.5)
        ),
        "GetRealOutputDerivatives": lambda c: host.call(
            "GetRealOutputDerivatives", c, r("y"), 1, (c_int * 1)(1), (c_double * 1)()
        ),
        "DoStep": lambda c: host.call("DoStep", c, 0.1, 0.1, 1),
        "CancelStep": lambda c: host.call("CancelStep", c),
        "GetStatus": lambda c: host.call("GetStatus", c, 0, byref(c_int())),
        "GetRealStatus": lambda c: host.call("GetRealStatus", c, 2, byref(c_double())),
        "GetIntegerStatus": lambda c: host.call("GetIntegerStatus", c, 0, byref(c_int())),
        "GetBooleanStatus": lambda c: host.call("GetBooleanStatus", c, 3, byref(c_int())),
        "GetStringStatus": lambda c: host.call("GetStringStatus", c, 1, byref(c_char_p())),
        "FreeInstance": free_instance,
    }


def scenario_table(spec: dict) -> dict:
    """Every call in one state, each on a fresh instance: status and messages."""
    host = Host(spec["fmu"])
    out = {}
    for name, function in calls(host).items():
        c = reach(host, spec["state"])
        mark = len(host.logs)
        status, messages = function(c)
        out[name] = {"status": status, "messages": messages, "all": host.logs[mark:]}
        host.free(c)  # also for "Freed": a second free must be harmless
    return out


def scenario_sequence(spec: dict) -> dict:
    """The call sequences of the issue, each from a fresh instance: the status of every call."""
    host = Host(spec["fmu"])
    out = []
    for sequence in spec["sequences"]:
        c = host.instantiate()
        table = calls(host)
        statuses = []
        for name in sequence:
            status, messages = table[name](c)
            statuses.append([name, status, messages])
        host.free(c)
        out.append(statuses)
    return {"results": out}


# ----------------------------------------------------------------------------- misuse


def scenario_misuse(spec: dict) -> dict:
    """One misuse case (spec["case"]) against a fresh instance; what came back."""
    host = Host(spec["fmu"])
    case = spec["case"]
    report: dict = {"case": case}
    if case == "non_utf8_name":
        name = b"probe-\xff\xfe-\xc3("
        c = host.instantiate(name)
        report["instantiated"] = bool(c)
        for step in (
            ("SetupExperiment", c, 0, 0.0, 0.0, 0, 0.0),
            ("EnterInitializationMode", c),
            ("ExitInitializationMode", c),
            ("DoStep", c, 0.0, 0.1, 1),
        ):
            report[step[0]] = host.call(*step)[0]
        kind, variable, value = spec["fail"]  # an input that makes the next step fail
        if kind == "Integer":
            host.call("SetInteger", c, host.refs(variable), 1, (c_int * 1)(value))
        else:
            host.call("SetReal", c, host.refs(variable), 1, (c_double * 1)(float(value)))
        report["failing_step"] = host.call("DoStep", c, 0.1, 0.1, 1)[0]
        report["names"] = sorted({m["instance"] for m in host.logs})
        report["error_hex"] = [m["message_hex"] for m in host.logs if m["status"] == 3]
        host.free(c)
        report["name_hex"] = name.hex()
        return report
    c = host.instantiate()
    report["instantiated"] = bool(c)
    host.call("SetupExperiment", c, 0, 0.0, 0.0, 0, 0.0)
    host.call("EnterInitializationMode", c)
    if case == "set_string_non_utf8":
        vr = host.refs(spec["variable"])
        report["bad"] = host.call("SetString", c, vr, 1, (c_char_p * 1)(b"caf\xe9 \xff"))
        report["reset"] = host.call("Reset", c)[0]  # the failure left the instance in Error
        report["null"] = host.call("SetString", c, vr, 1, (c_char_p * 1)(None))
        host.call("Reset", c)
        report["good"] = host.call("SetString", c, vr, 1, (c_char_p * 1)(spec["good"].encode()))
        host.call("SetupExperiment", c, 0, 0.0, 0.0, 0, 0.0)
        host.call("EnterInitializationMode", c)
    elif case in ("get_boolean", "set_boolean"):
        vr = (c_uint * 1)(spec["vr"])
        if case == "get_boolean":
            report["result"] = host.call("GetBoolean", c, vr, 1, (c_int * 1)())
        else:
            report["result"] = host.call("SetBoolean", c, vr, 1, (c_int * 1)(1))
    host.call("ExitInitializationMode", c)
    if case == "double_free_state":
        state = _state_of(host, c)
        stale = c_void_p(state.value)
        report["first"] = host.call("FreeFMUstate", c, byref(state))
        report["nulled"] = state.value is None
        report["second"] = host.call("FreeFMUstate", c, byref(stale))
        report["null_ok"] = host.call("FreeFMUstate", c, byref(c_void_p()))
    elif case == "set_freed_state":
        state = _state_of(host, c)
        stale = c_void_p(state.value)
        host.call("FreeFMUstate", c, byref(state))
        report["set"] = host.call("SetFMUstate", c, stale)
        report["serialize"] = host.call(
            "SerializeFMUstate", c, stale, create_string_buffer(64), c_size_t(64)
        )
        report["size"] = host.call("SerializedFMUstateSize", c, stale, byref(c_size_t()))
        report["null"] = host.call("SetFMUstate", c, None)
        report["garbage"] = host.call("SetFMUstate", c, c_void_p(0x1234))
    elif case == "foreign_state":
        other = host.instantiate(b"other")
        state = _state_of(host, other)
        report["set"] = host.call("SetFMUstate", c, state)
        report["free"] = host.call("FreeFMUstate", c, byref(c_void_p(state.value)))
        report["owner_still_has_it"] = host.call("FreeFMUstate", other, byref(state))
        host.free(other)
    elif case == "bad_deserialize":
        good = _serialized(host, c)
        for label, data in (
            ("empty", b""),
            ("short", good[:10]),
            ("truncated", good[: len(good) // 2]),
            ("garbage", b"\x00" * len(good)),
            ("header_only", good[:40]),
        ):
            report[label] = host.call("DeSerializeFMUstate", c, data, len(data), byref(c_void_p()))
        # A well-formed header before a corrupt model state: the model's own reader decides.
        corrupt = good[:40] + bytes(b ^ 0xFF for b in good[40:])
        state = c_void_p()
        report["corrupt"] = host.call("DeSerializeFMUstate", c, corrupt, len(corrupt), byref(state))
        if state.value is not None:
            report["corrupt_set"] = host.call("SetFMUstate", c, state)
            host.call("FreeFMUstate", c, byref(state))
        report["good"] = host.call("DeSerializeFMUstate", c, good, len(good), byref(c_void_p()))
    elif case == "reused_state":
        # States freed and new ones taken, more than glibc's per-size cache holds, so that
        # malloc gives new states freed memory: the freed handles must stay unknown.
        stale = [_state_of(host, c).value for _ in range(16)]
        for handle in stale:
            host.call("FreeFMUstate", c, byref(c_void_p(handle)))
        fresh = [_state_of(host, c) for _ in range(8)]
        report["distinct"] = not {f.value for f in fresh} & set(stale)
        report["set_stale"] = [host.call("SetFMUstate", c, c_void_p(h)) for h in stale]
        report["free_stale"] = [host.call("FreeFMUstate", c, byref(c_void_p(h))) for h in stale]
        host.call("Reset", c)  # the refusals left the instance in Error
        report["set_fresh"] = [host.call("SetFMUstate", c, f) for f in fresh]
        for f in fresh:
            host.call("FreeFMUstate", c, byref(f))
    elif case == "reused_instance":
        # Instances freed and new ones made: more than glibc's per-size cache holds, so that
        # malloc gives new instances freed memory. Freed handles must never reach them.
        stale = [c] + [host.instantiate(b"more") for _ in range(15)]
        for handle in stale:
            host.free(handle)
        successors = [host.instantiate(b"successor") for _ in range(8)]
        report["distinct"] = not set(successors) & set(stale)  # ctypes gives ints
        report["setup_stale"] = [
            host.call("SetupExperiment", h, 0, 0.0, 0.0, 0, 0.0) for h in stale
        ]
        for handle in stale:
            host.free(handle)  # a second free of each freed handle: the successors live on
        report["successor"] = [
            [
                host.call("SetupExperiment", h, 0, 0.0, 0.0, 0, 0.0)[0],
                host.call("EnterInitializationMode", h)[0],
                host.call("ExitInitializationMode", h)[0],
            ]
            for h in successors
        ]
        for handle in successors:
            host.free(handle)
        return report
    elif case == "other_gateway":
        # A second copy of a gateway in the process: another FMU, or the same one extracted
        # again (each extraction is its own library). Its instances and states are foreign.
        peer = Host(spec["peer"])
        peer.logs = host.logs  # fmpy's logger proxy keeps one Python logger: the last one
        p = peer.instantiate(b"peer")
        peer.call("SetupExperiment", p, 0, 0.0, 0.0, 0, 0.0)
        peer.call("EnterInitializationMode", p)
        peer.call("ExitInitializationMode", p)
        own = [_state_of(host, c) for _ in range(3)]
        theirs = [_state_of(peer, p) for _ in range(3)]
        handles = [c, p, *(s.value for s in own + theirs)]
        report["distinct"] = len(set(handles)) == len(handles)
        report["set_theirs"] = [host.call("SetFMUstate", c, s) for s in theirs]
        host.call("Reset", c)  # each refusal left the instance in Error
        report["free_theirs"] = [
            host.call("FreeFMUstate", c, byref(c_void_p(s.value))) for s in theirs
        ]
        host.call("Reset", c)
        report["set_own"] = [host.call("SetFMUstate", c, s) for s in own]
        report["peer_set_own"] = [peer.call("SetFMUstate", p, s) for s in theirs]
        # the peer's instance through this library's functions: unknown here
        report["setup_peer"] = host.call("SetupExperiment", p, 0, 0.0, 0.0, 0, 0.0)
        host.free(p)  # and not freed by this library
        report["peer_alive"] = peer.call("DoStep", p, 0.0, 0.01, 1)
        peer.free(p)
        peer.unload()
        # Unloaded and loaded again: the new copy hands out none of the old copy's handles.
        again = Host(spec["peer"])
        again.logs = host.logs
        q = again.instantiate(b"again")
        fresh = _state_of(again, q)
        report["reloaded_distinct"] = bool(q) and q not in handles and fresh.value not in handles
        report["reloaded_stale"] = again.call("SetupExperiment", p, 0, 0.0, 0.0, 0, 0.0)
        again.free(q)
        again.unload()
    elif case == "after_free":
        host.free(c)
        host.free(c)  # a second free of the same pointer
        report["doStep"] = host.call("DoStep", c, 0.0, 0.1, 1)
        report["getReal"] = host.call("GetReal", c, host.refs("y"), 1, (c_double * 1)())
        report["setDebugLogging"] = host.call("SetDebugLogging", c, 1, 0, None)
        report["garbage"] = host.call("Terminate", c_void_p(0xDEADBEEF))
        host.free(c_void_p(0xDEADBEEF))
        host.free(None)
        return report
    host.free(c)
    return report


# ----------------------------------------------------------------------------- memory


def _rss_kib() -> float:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1024


def _cycle(host: Host, steps: int, real: list[str]) -> None:
    c = host.instantiate()
    assert c, host.logs[-3:]
    host.call("SetupExperiment", c, 0, 0.0, 0.0, 0, 0.0)
    host.call("EnterInitializationMode", c)
    assert host.call("ExitInitializationMode", c)[0] <= 1, host.logs[-3:]
    refs = host.refs(*real)
    values = (c_double * len(real))()
    for k in range(steps):
        assert host.call("DoStep", c, 0.01 * k, 0.01, 1)[0] <= 1, host.logs[-3:]
        host.call("GetReal", c, refs, len(real), values)
    assert host.call("Terminate", c)[0] == 0
    host.free(c)


def scenario_cycles(spec: dict) -> dict:
    """Instantiate, step and free each FMU n times (fresh extraction each time, or one)."""
    report: dict = {"rss_kib": [], "cycles": spec["n"]}
    fmus = spec["fmus"]
    real = spec.get("real", {})
    hosts = {} if spec["fresh"] else {f: Host(f) for f in fmus}
    sys_path = len(sys.path)
    # "copies": {fmu: [folders]}, one fresh extraction per cycle made beforehand by the test.
    copies = {f: list(folders) for f, folders in spec.get("copies", {}).items()}
    for k in range(spec["warmup"] + spec["n"]):
        if k == spec["warmup"]:
            gc.collect()
            report["rss_kib"].append(_rss_kib())
        if k == 1 and spec.get("freeze"):
            # Everything imported by now is kept for good: the full collection the bridge
            # runs at every fmi2FreeInstance then scans only what the cycles create (under
            # valgrind that is most of a cycle's time).
            gc.freeze()
        for f in fmus:
            if copies:
                host = Host(f, copies[f].pop(), extracted=True)
            else:
                host = Host(f) if spec["fresh"] else hosts[f]
            _cycle(host, spec["steps"], real.get(f, []))
            if spec["fresh"]:
                host.unload(remove=not copies)  # the test removes its copies itself
    gc.collect()
    report["rss_kib"].append(_rss_kib())
    report["sys_path_growth"] = len(sys.path) - sys_path
    names = set(spec.get("classes", []))
    report["classes"] = sum(
        1 for o in gc.get_objects() if isinstance(o, type) and o.__name__ in names
    )
    report["instances"] = sum(1 for o in gc.get_objects() if type(o).__name__ in names)
    return report


def scenario_rollback(spec: dict) -> dict:
    """Save a state, fail a step, roll back with fmi2SetFMUstate, step again."""
    host = Host(spec["fmu"])
    c = reach(host, "StepComplete")
    state = _state_of(host, c)
    host.call("SetInteger", c, host.refs("mode"), 1, (c_int * 1)(2))
    report = {"error_step": host.call("DoStep", c, 0.0, 0.1, 1)[0]}
    report["refused_in_error"] = host.call("DoStep", c, 0.1, 0.1, 1)[0]
    report["set"] = host.call("SetFMUstate", c, state)[0]
    report["step_after_rollback"] = host.call("DoStep", c, 0.0, 0.1, 1)[0]
    host.call("FreeFMUstate", c, byref(state))
    host.free(c)
    return report


def _get_string(host: Host, c, name: str) -> bytes:
    values = (c_char_p * 1)()
    status, messages = host.call("GetString", c, host.refs(name), 1, values)
    assert status == 0, messages
    return values[0]


def scenario_io(spec: dict) -> dict:
    """Which path each Real call takes with the io buffers of each kind (GwIo), and what it
    gives: by instance name, the kind of buffers io_buffers() returns."""
    report: dict = {}
    host = Host(spec["io"])
    u = host.refs("u0", "u1", "u2")
    y = host.refs("y0", "y1", "y2")
    for kind in spec["kinds"]:
        c = host.instantiate(kind.encode())
        if not c:
            report[kind] = {"instantiate": host.logs[-3:]}
            continue
        for call in (("SetupExperiment", c, 0, 0.0, 0.0, 0, 0.0), ("EnterInitializationMode", c)):
            host.call(*call)
        host.call("ExitInitializationMode", c)
        seen = {}
        seen["set"] = host.call("SetReal", c, u, 3, (c_double * 3)(1.5, -2.0, 0.25))[0]
        seen["set_path"] = _get_string(host, c, "seen").decode()
        seen["rates"] = host.call(
            "SetRealInputDerivatives", c, u, 2, (c_int * 2)(1, 1), (c_double * 2)(0.5, 0.25)
        )[0]
        seen["rates_path"] = _get_string(host, c, "seen").decode()
        seen["rates2"] = host.call(
            "SetRealInputDerivatives", c, u, 1, (c_int * 1)(2), (c_double * 1)(9.0)
        )[0]
        seen["rates2_path"] = _get_string(host, c, "seen").decode()
        host.call("DoStep", c, 0.0, 0.1, 1)
        out = (c_double * 3)()
        seen["get"] = host.call("GetReal", c, y, 3, out)[0]
        seen["get_path"] = _get_string(host, c, "seen").decode()
        seen["y"] = list(out)
        # More references than the buffers hold (repeats are allowed): the views take them.
        many = host.refs("y2", "y0", "y1", "y0", "y2")
        out5 = (c_double * 5)()
        seen["get5"] = host.call("GetReal", c, many, 5, out5)[0]
        seen["get5_path"] = _get_string(host, c, "seen").decode()
        seen["y5"] = list(out5)
        seen["set0"] = host.call("SetReal", c, u, 0, (c_double * 1)())[0]
        report[kind] = seen
        host.free(c)
    return report


def scenario_protocol(spec: dict) -> dict:
    """The bridge's protocol details, observed through fmpy's raw calls."""
    import threading

    report: dict = {}
    fast = Host(spec["fast"])
    c = reach(fast, "StepComplete")
    u = fast.refs("u0", "u1", "u2")
    y = fast.refs("y0", "y1", "y2")
    report["set"] = fast.call("SetReal", c, u, 3, (c_double * 3)(1.5, -2.0, 0.25))
    report["seen_set"] = _get_string(fast, c, "seen").decode()
    report["step"] = fast.call("DoStep", c, 0.0, 0.1, 1)
    report["seen_step"] = _get_string(fast, c, "seen").decode()
    out = (c_double * 3)()
    report["get"] = fast.call("GetReal", c, y, 3, out)
    report["y"] = list(out)
    report["seen_get"] = _get_string(fast, c, "seen").decode()
    report["fast_input_derivatives"] = fast.call(
        "SetRealInputDerivatives", c, u, 1, (c_int * 1)(1), (c_double * 1)(0.5)
    )
    report["fast_output_derivatives"] = fast.call(
        "GetRealOutputDerivatives", c, y, 1, (c_int * 1)(1), (c_double * 1)()
    )
    fast.free(c)

    full = Host(spec["full"])
    c = reach(full, "InitializationMode")
    label = full.refs("label")
    text = "café ☕ 100%s"
    report["set_utf8"] = full.call("SetString", c, label, 1, (c_char_p * 1)(text.encode()))
    two = (c_char_p * 2)()
    report["get_two"] = full.call("GetString", c, full.refs("label", "label"), 2, two)
    report["strings"] = [v.decode() for v in two]
    report["strings_same_buffer"] = bytes(two[0]) == bytes(two[1]) == text.encode()
    full.call("SetInteger", c, full.refs("k"), 1, (c_int * 1)(5))
    report["reset"] = full.call("Reset", c)
    k = (c_int * 1)()
    full.call("SetupExperiment", c, 0, 0.0, 0.0, 0, 0.0)
    full.call("EnterInitializationMode", c)
    full.call("GetInteger", c, full.refs("k"), 1, k)
    report["k_after_reset"] = k[0]
    full.call("ExitInitializationMode", c)
    report["full_output_derivatives"] = full.call(
        "GetRealOutputDerivatives", c, full.refs("y"), 1, (c_int * 1)(1), (c_double * 1)()
    )
    full.free(c)

    # Any thread may call, one after the other (the bridge takes the GIL itself).
    c = full.instantiate()
    results: list = []

    def run(calls):
        for call in calls:
            results.append(call())

    threads = [
        lambda: full.call("SetupExperiment", c, 0, 0.0, 0.0, 0, 0.0)[0],
        lambda: full.call("EnterInitializationMode", c)[0],
        lambda: full.call("ExitInitializationMode", c)[0],
        lambda: full.call("DoStep", c, 0.0, 0.1, 1)[0],
    ]
    for call in threads:
        t = threading.Thread(target=run, args=([call],))
        t.start()
        t.join()
    report["threaded"] = results
    full.free(c)
    return report


def scenario_reproducer(spec: dict) -> dict:
    """The issue's reproducer: n instantiate/free cycles of one FMU in one fmpy process, each on
    a fresh extraction, through fmpy's own methods (freeInstance also unloads the library);
    then this process exits normally, through the interpreter's own finalisation."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(spec["fmu"])
    for k in range(spec["n"]):
        unzip = extract(spec["fmu"], unzipdir=tempfile.mkdtemp(prefix="gwrepro_"))
        slave = FMU2Slave(
            guid=md.guid,
            unzipDirectory=unzip,
            modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName=f"agents{k}",
        )
        slave.instantiate()
        slave.freeInstance()
        shutil.rmtree(unzip, ignore_errors=True)
    return {"cycles": spec["n"]}


SCENARIOS = {
    "reproducer": scenario_reproducer,
    "protocol": scenario_protocol,
    "io": scenario_io,
    "rollback": scenario_rollback,
    "table": scenario_table,
    "sequence": scenario_sequence,
    "misuse": scenario_misuse,
    "cycles": scenario_cycles,
}


if __name__ == "__main__":
    result = SCENARIOS[sys.argv[1]](json.loads(sys.argv[2]))
    print(json.dumps(result))
    sys.stdout.flush()
