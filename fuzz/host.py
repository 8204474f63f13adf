"""One FMU under test, driven through fmpy's FMU2Slave as a user of fmpy drives it.

`Fmu` is an FMU extracted once per worker; `Instance` is one fmpy FMU2Slave on it with its
own logger. Every call goes through `Instance.call` (fmpy's methods, which raise on a status
worse than fmi2Warning) or `Instance.raw` (fmpy's ctypes function of the same loaded library,
for what its wrapper cannot express: a freed pointer, a NULL array, bytes that are not UTF-8);
both return a `Call` with the status and the messages logged during it.
"""

from __future__ import annotations

import itertools
import tempfile
from ctypes import byref, c_void_p
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fmpy import calloc, extract, free
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.logging import addLoggerProxy

if TYPE_CHECKING:
    from collections.abc import Callable

_KEYS = itertools.count(1)
_LIVE: dict[int, Instance] = {}


def _dispatch(env: Any, instance: bytes, status: int, category: bytes, message: bytes) -> None:
    """The one logger given to fmpy's proxy, which keeps a single Python logger per process:
    each message goes to the instance whose componentEnvironment it carries."""
    target = _LIVE.get(int(env or 0))
    if target is not None:
        target.on_log(instance, status, message)


_DISPATCH = fmi2CallbackLoggerTYPE(_dispatch)

#: When a list, every call of every instance is described into it (--trace).
TRACE: list[str] | None = None


def _traced(call: Call) -> Call:
    if TRACE is not None:
        TRACE.append(call.describe())
    return call


OK, WARNING, DISCARD, ERROR, FATAL, PENDING = range(6)
STATUS_NAMES = ("fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal", "fmi2Pending")
#: fmi2StatusKind
LAST_SUCCESSFUL_TIME, TERMINATED = 2, 3


@dataclass
class Message:
    """One message the FMU logged."""

    status: int
    text: str
    raw: bytes
    instance: bytes


@dataclass
class Call:
    """One FMI call: its name, status, result and the messages logged during it."""

    name: str
    status: int
    messages: list[Message]
    value: Any = None
    #: set when fmpy raised something other than its FMICallException
    exception: str | None = None

    @property
    def ok(self) -> bool:
        return self.status <= WARNING

    def errors(self) -> list[str]:
        """The messages logged at fmi2Error or worse."""
        return [m.text for m in self.messages if m.status >= ERROR]

    def describe(self) -> str:
        status = STATUS_NAMES[self.status] if 0 <= self.status < 6 else str(self.status)
        texts = "; ".join(m.text.splitlines()[0] if m.text else "" for m in self.messages)
        return f"{self.name} -> {status}" + (f" [{texts[:600]}]" if texts else "")


class Fmu:
    """A built FMU extracted once (per worker), with its catalogue."""

    def __init__(self, info: dict[str, Any], workdir: Path | None = None) -> None:
        self.info = info
        self.name: str = info["fmu"]
        self.guid: str = info["guid"]
        self.identifier: str = info["identifier"]
        base = Path(workdir or tempfile.mkdtemp(prefix="fuzz_"))
        self.unzip = Path(extract(info["path"], unzipdir=str(base / self.name)))
        self.variables: dict[str, dict[str, Any]] = info["variables"]
        self.parameters: list[dict[str, Any]] = info["parameters"]
        self.inputs: list[dict[str, Any]] = info["inputs"]
        self.outputs: list[dict[str, Any]] = info["outputs"]
        self.output_vrs = [o["vr"] for o in self.outputs]
        self.input_vrs = [i["vr"] for i in self.inputs]
        self.reals = [v["vr"] for v in self.variables.values() if v["type"] == "Real"]
        self.integers = [v["vr"] for v in self.variables.values() if v["type"] == "Integer"]
        self.strings = [v["vr"] for v in self.variables.values() if v["type"] == "String"]
        self.by_vr = {v["vr"]: v for v in self.variables.values()}
        self.uri = (self.unzip / "resources").as_uri()

    def vr(self, name: str) -> int:
        return int(self.variables[name]["vr"])

    def default(self, name: str) -> Any:
        return self.variables[name]["start"]


def _getter(kind: str) -> Callable[[Instance, list[int]], Call]:
    """Instance.get_<kind>: fmi2Get<kind> of the value references."""

    def get(self: Instance, vrs: list[int]) -> Call:
        return self.call(f"fmi2Get{kind}", lambda: getattr(self.slave, f"get{kind}")(vrs))

    return get


def _setter(kind: str) -> Callable[[Instance, list[int], list[Any]], Call]:
    """Instance.set_<kind>: fmi2Set<kind> of the value references to the values."""

    def set_(self: Instance, vrs: list[int], values: list[Any]) -> Call:
        return self.call(f"fmi2Set{kind}", lambda: getattr(self.slave, f"set{kind}")(vrs, values))

    return set_


class Instance:
    """One fmpy FMU2Slave (its own load of the library) and its log."""

    def __init__(self, fmu: Fmu, name: str = "fuzz", logging_on: bool = False) -> None:
        self.fmu = fmu
        self.name = name
        self.logging_on = logging_on
        self.log: list[Message] = []
        self.slave = FMU2Slave(
            guid=fmu.guid,
            unzipDirectory=str(fmu.unzip),
            modelIdentifier=fmu.identifier,
            instanceName=name,
        )
        self.key = next(_KEYS)
        _LIVE[self.key] = self
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = _DISPATCH
        self.callbacks.componentEnvironment = c_void_p(self.key)
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(byref(self.callbacks))
        self.component: Any = None
        self.freed = False
        self.unloaded = False
        #: the model's time as the trial knows it (the next step starts there)
        self.time = 0.0

    def on_log(self, instance: bytes, status: int, message: bytes) -> None:
        raw = message or b""
        self.log.append(Message(int(status), raw.decode("utf-8", "replace"), raw, instance or b""))

    # -- calls ----------------------------------------------------------------------------------
    def call(self, name: str, fn: Callable[[], Any]) -> Call:
        """Run fmpy's method fn; its FMICallException becomes the status."""
        mark = len(self.log)
        try:
            value = fn()
        except FMICallException as exc:
            return _traced(Call(name, int(exc.status), self.log[mark:]))
        except Exception as exc:  # fmpy itself failed (e.g. fmi2Instantiate returned NULL)
            failed = f"{type(exc).__name__}: {exc}"
            return _traced(Call(name, ERROR, self.log[mark:], exception=failed))
        messages = self.log[mark:]
        status = WARNING if any(m.status == WARNING for m in messages) else OK
        return _traced(Call(name, status, messages, value))

    def raw(self, function: str, *args: Any) -> Call:
        """fmpy's ctypes function fmi2<function> of this library, called with args as given."""
        mark = len(self.log)
        try:
            result = getattr(self.slave, "fmi2" + function)(*args)
        except FMICallException as exc:
            return _traced(Call("fmi2" + function, int(exc.status), self.log[mark:]))
        status = OK if result is None else int(result)
        return _traced(Call("fmi2" + function, status, self.log[mark:], result))

    # -- life cycle -----------------------------------------------------------------------------
    def instantiate(self) -> Call:
        call = self.call(
            "fmi2Instantiate",
            lambda: self.slave.instantiate(callbacks=self.callbacks, loggingOn=self.logging_on),
        )
        if call.ok:
            self.component = self.slave.component
        return call

    def free(self) -> None:
        """fmi2FreeInstance (once) and unload the library, as fmpy's freeInstance does."""
        if not self.freed and self.component is not None:
            self.slave.fmi2FreeInstance(self.component)
        self.freed = True
        self.unload()

    def unload(self) -> None:
        if not self.unloaded:
            self.unloaded = True
            self.slave.freeLibrary()
            _LIVE.pop(self.key, None)

    # -- shorthands over fmpy's methods -----------------------------------------------------------
    def setup(
        self, start: float = 0.0, stop: float | None = None, tol: float | None = None
    ) -> Call:
        call = self.call(
            "fmi2SetupExperiment",
            lambda: self.slave.setupExperiment(tolerance=tol, startTime=start, stopTime=stop),
        )
        if call.ok:
            self.time = start
        return call

    def enter(self) -> Call:
        return self.call("fmi2EnterInitializationMode", self.slave.enterInitializationMode)

    def exit(self) -> Call:
        return self.call("fmi2ExitInitializationMode", self.slave.exitInitializationMode)

    def do_step(self, t: float, h: float) -> Call:
        return self.call("fmi2DoStep", lambda: self.slave.doStep(t, h))

    def terminate(self) -> Call:
        return self.call("fmi2Terminate", self.slave.terminate)

    def reset(self) -> Call:
        return self.call("fmi2Reset", self.slave.reset)

    # fmi2Get<Type> and fmi2Set<Type> for each type, through fmpy's getReal, setReal, ….
    get_real = _getter("Real")
    set_real = _setter("Real")
    get_integer = _getter("Integer")
    set_integer = _setter("Integer")
    get_boolean = _getter("Boolean")
    set_boolean = _setter("Boolean")
    get_string = _getter("String")
    set_string = _setter("String")

    def set_derivatives(self, vrs: list[int], orders: list[int], values: list[float]) -> Call:
        return self.call(
            "fmi2SetRealInputDerivatives",
            lambda: self.slave.setRealInputDerivatives(vrs, orders, values),
        )

    def setter(self, kind: str) -> Callable[[list[int], list[Any]], Call]:
        """fmi2Set<kind> for an FMI type name."""
        setters: dict[str, Callable[[list[int], list[Any]], Call]] = {
            "Real": self.set_real,
            "Integer": self.set_integer,
            "String": self.set_string,
            "Boolean": self.set_boolean,
        }
        return setters[kind]

    def get_state(self) -> Call:
        return self.call("fmi2GetFMUstate", self.slave.getFMUstate)

    def set_state(self, state: c_void_p) -> Call:
        return self.call("fmi2SetFMUstate", lambda: self.slave.setFMUstate(state))

    def free_state(self, state: c_void_p) -> Call:
        return self.call("fmi2FreeFMUstate", lambda: self.slave.freeFMUstate(state))

    def serialize(self, state: c_void_p) -> Call:
        return self.call("fmi2SerializeFMUstate", lambda: self.slave.serializeFMUstate(state))

    def deserialize(self, data: bytes) -> Call:
        return self.call("fmi2DeSerializeFMUstate", lambda: self.slave.deSerializeFMUstate(data))

    def last_time(self) -> Call:
        return self.call(
            "fmi2GetRealStatus", lambda: self.slave.getRealStatus(LAST_SUCCESSFUL_TIME)
        )


@dataclass
class Pool:
    """The instances a trial made, freed (and their libraries unloaded) at its end."""

    instances: list[Instance] = field(default_factory=list)

    def add(self, instance: Instance) -> Instance:
        self.instances.append(instance)
        return instance

    def close(self) -> None:
        for inst in reversed(self.instances):
            inst.free()
        self.instances.clear()
