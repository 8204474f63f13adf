"""The fmpy layer: load an FMU as an FMU2Slave, address variables by name, keep its log."""

from __future__ import annotations

import itertools
import shutil
import tempfile
from collections.abc import Callable
from ctypes import byref, c_void_p
from dataclasses import dataclass, field
from pathlib import Path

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

from orchestrator.errors import CoSimError

_KEYS = itertools.count(1)
_LIVE: dict[int, FmuInstance] = {}


def _dispatch(env, instance, status, category, message) -> None:
    """The one logger given to fmpy's proxy: hands each message to the instance it came from."""
    target = _LIVE.get(int(env or 0))
    if target is not None:
        target._on_log(instance, status, category, message)


_DISPATCH = fmi2CallbackLoggerTYPE(_dispatch)


class FmuError(CoSimError):
    """An FMI call failed; carries the status and the FMU's own log messages for that call."""


@dataclass(frozen=True)
class LogRecord:
    """One message an FMU logged."""

    instance: str
    status: int
    category: str
    message: str


@dataclass
class FmuInstance:
    """An instantiated co-simulation FMU with its value references and its log."""

    path: Path
    instance_name: str
    logging_on: bool = True
    unzip_dir: Path | None = None
    log: list[LogRecord] = field(default_factory=list)
    #: Called with each message as the FMU logs it (e.g. to show it to the user).
    sink: Callable[[LogRecord], None] | None = None

    def __post_init__(self) -> None:
        self.path = Path(self.path)
        self.md = read_model_description(str(self.path))
        self._own_dir = self.unzip_dir is None
        self.unzip_dir = Path(
            extract(str(self.path), unzipdir=tempfile.mkdtemp(prefix="dps_fmu_"))
            if self.unzip_dir is None
            else self.unzip_dir
        )
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.variables = {v.name: v for v in self.md.modelVariables}
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = _DISPATCH
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        # fmpy's logger proxy keeps one Python logger for the whole process, so every instance
        # registers the same dispatcher and is told apart by its componentEnvironment.
        self._key = next(_KEYS)
        _LIVE[self._key] = self
        self._callbacks.componentEnvironment = c_void_p(self._key)
        addLoggerProxy(byref(self._callbacks))
        self.slave = FMU2Slave(
            guid=self.md.guid,
            unzipDirectory=str(self.unzip_dir),
            modelIdentifier=self.md.coSimulation.modelIdentifier,
            instanceName=self.instance_name,
        )
        self._mark = 0
        self.call(
            "fmi2Instantiate",
            lambda: self.slave.instantiate(callbacks=self._callbacks, loggingOn=self.logging_on),
        )

    def _on_log(self, instance, status, category, message) -> None:
        record = LogRecord(
            instance=(instance or b"").decode("utf-8", "replace"),
            status=int(status),
            category=(category or b"").decode("utf-8", "replace"),
            message=(message or b"").decode("utf-8", "replace"),
        )
        self.log.append(record)
        if self.sink is not None:
            self.sink(record)

    def messages_since_mark(self) -> list[str]:
        """Messages logged since the last FMI call began."""
        return [r.message for r in self.log[self._mark :]]

    def call(self, name: str, fn):
        """Run one FMI call; raise FmuError with the FMU's messages if fmpy reports a failure."""
        self._mark = len(self.log)
        try:
            return fn()
        except FMICallException as exc:
            raise FmuError(
                self.instance_name, name, int(exc.status), self.messages_since_mark()
            ) from exc
        except Exception as exc:  # fmpy raises a bare Exception when fmi2Instantiate returns NULL
            raise FmuError(
                self.instance_name, name, 3, self.messages_since_mark() or [str(exc)]
            ) from exc

    def names(self, prefix: str) -> list[str]:
        """Structured names `prefix[1]`, `prefix[2]`, … in index order."""
        out = [n for n in self.vr if n.startswith(prefix + "[")]
        return sorted(out, key=lambda n: int(n[len(prefix) + 1 : -1]))

    def set(self, values: dict[str, float | int | str]) -> None:
        """Set variables by name, grouped by type."""
        unknown = [k for k in values if k not in self.variables]
        if unknown:
            raise FmuError(
                self.instance_name,
                "set",
                3,
                [f"{self.instance_name} has no variable {unknown[0]!r}"],
            )
        reals = {k: v for k, v in values.items() if self.variables[k].type == "Real"}
        ints = {k: v for k, v in values.items() if self.variables[k].type == "Integer"}
        strs = {k: v for k, v in values.items() if self.variables[k].type == "String"}
        if reals:
            self.call(
                "fmi2SetReal",
                lambda: self.slave.setReal(
                    [self.vr[k] for k in reals], [float(v) for v in reals.values()]
                ),
            )
        if ints:
            self.call(
                "fmi2SetInteger",
                lambda: self.slave.setInteger(
                    [self.vr[k] for k in ints], [int(v) for v in ints.values()]
                ),
            )
        if strs:
            self.call(
                "fmi2SetString",
                lambda: self.slave.setString(
                    [self.vr[k] for k in strs], [str(v) for v in strs.values()]
                ),
            )

    def get(self, names: list[str]) -> list[float]:
        """Real values by name."""
        return self.call("fmi2GetReal", lambda: self.slave.getReal([self.vr[n] for n in names]))

    def free(self) -> None:
        """Free the instance and, when we extracted it, remove the unzipped folder."""
        try:
            self.slave.freeInstance()
        finally:
            _LIVE.pop(self._key, None)
            if self._own_dir:
                shutil.rmtree(self.unzip_dir, ignore_errors=True)
