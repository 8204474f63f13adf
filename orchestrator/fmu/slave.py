"""The fmpy layer: one adapter over fmpy's FMU2Slave that loads an FMU, addresses its variables
by name, keeps its log, and answers the master's Slave calls.

Value references are looked up once per list of names; every FMI call goes through `call`,
which turns a failure into an FmuError carrying the FMU's own messages for that call. The
master's per-step calls (`get`, `set`, `set_rates`, `do_step`) skip fmpy's per-call wrappers:
each list of names gets its value-reference array and a value buffer once (`_Block`), and the
FMI function is called on them directly, with the same status check.
"""

from __future__ import annotations

import itertools
import shutil
import time
from collections.abc import Callable, Mapping
from ctypes import byref, c_double, c_int, c_uint, c_void_p
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any, NoReturn

import numpy as np
from fmpy import calloc, free, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.logging import addLoggerProxy

from fmus.common import names as fmi_names
from orchestrator.errors import CoSimError
from orchestrator.fmu.extract import fresh_folder, place_files, unpack

_KEYS = itertools.count(1)
_LIVE: dict[int, FmuSlave] = {}


def _dispatch(env, instance, status, category, message) -> None:
    """The one logger given to fmpy's proxy: hands each message to the instance it came from."""
    target = _LIVE.get(int(env or 0))
    if target is not None:
        target._on_log(instance, status, category, message)


_DISPATCH = fmi2CallbackLoggerTYPE(_dispatch)


_DESCRIPTIONS: dict[tuple[str, int], Any] = {}


def model_description(path: Path) -> Any:
    """fmpy's ModelDescription of an FMU, read once per file version in this process (a
    64-agent FMU's description takes longer to parse than its run's first second)."""
    p = Path(path).resolve()
    key = (str(p), p.stat().st_mtime_ns)
    md = _DESCRIPTIONS.get(key)
    if md is None:
        if len(_DESCRIPTIONS) >= 64:
            _DESCRIPTIONS.pop(next(iter(_DESCRIPTIONS)))
        md = _DESCRIPTIONS[key] = read_model_description(str(p))
    return md


class FmuError(CoSimError):
    """An FMI call failed; carries the status and the FMU's own log messages for that call."""


#: fmi2Warning: worse than this is a failure (as fmpy counts it).
_WARNING = 1


class _Block:
    """One list of Real variables as the FMI calls take it: the value references, a value
    buffer (viewed as a numpy array) and, for input derivatives, the orders (all 1)."""

    __slots__ = ("n", "orders", "values", "view", "vrs")

    def __init__(self, refs: list[int]) -> None:
        self.n = len(refs)
        self.vrs = (c_uint * self.n)(*refs)
        self.values = (c_double * self.n)()
        self.view = np.ctypeslib.as_array(self.values)
        self.orders = (c_int * self.n)(*([1] * self.n))


@dataclass(frozen=True)
class LogRecord:
    """One message an FMU logged."""

    instance: str
    status: int
    category: str
    message: str


LogSink = Callable[[LogRecord], None]


class FmuSlave:
    """An instantiated co-simulation FMU with its value references and its log.

    With `unzip_dir` an existing extraction of the FMU is used (and kept when the slave is
    freed); without it the FMU is extracted into a temporary folder removed on free. `sink`
    gets each message as the FMU logs it (e.g. to show it to the user). `files` ({name: source})
    are copied into the FMU's resources before it is instantiated (a case's tables).
    """

    def __init__(
        self,
        path: Path,
        name: str,
        sink: LogSink | None = None,
        unzip_dir: Path | None = None,
        logging_on: bool = True,
        files: Mapping[str, Path] | None = None,
    ) -> None:
        self.path = Path(path)
        self.name = self.instance_name = name
        self.sink = sink
        self.log: list[LogRecord] = []
        self.call_seconds = 0.0
        self.md = model_description(self.path)
        self._own_dir = unzip_dir is None
        self.unzip_dir = (
            unpack(self.path, fresh_folder(self.path.stem)) if unzip_dir is None else unzip_dir
        )
        place_files(self.unzip_dir / "resources", files or {})
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.n_agents = len(self.names("theta"))
        self._vrs: dict[tuple[str, ...], list[int]] = {}
        self._blocks: dict[tuple[str, ...], _Block] = {}
        # FMI 2.0 allows fmi2Terminate only once initialised and not after an error (the
        # runtime refuses it otherwise): free alone is the way out then.
        self._terminable = False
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
            instanceName=name,
        )
        self._mark = 0
        try:
            self.call(
                "fmi2Instantiate",
                lambda: self.slave.instantiate(callbacks=self._callbacks, loggingOn=logging_on),
            )
        except BaseException:
            self._release()
            raise
        dll = self.slave.dll  # fmpy has given these their argument types
        self._get_real = dll.fmi2GetReal
        self._set_real = dll.fmi2SetReal
        self._set_rates = dll.fmi2SetRealInputDerivatives
        self._do_step = dll.fmi2DoStep
        self._component = self.slave.component

    # -- the log --------------------------------------------------------------------------------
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

    def call(self, name: str, fn: Callable[[], Any]) -> Any:
        """Run one FMI call; raise FmuError with the FMU's messages if fmpy reports a failure."""
        self._mark = len(self.log)
        t0 = time.perf_counter()
        try:
            return fn()
        except FMICallException as exc:
            self._terminable = False
            raise FmuError(self.name, name, int(exc.status), self.messages_since_mark()) from exc
        except Exception as exc:  # fmpy raises a bare Exception when fmi2Instantiate returns NULL
            self._terminable = False
            raise FmuError(self.name, name, 3, self.messages_since_mark() or [str(exc)]) from exc
        finally:
            self.call_seconds += time.perf_counter() - t0

    # -- names ------------------------------------------------------------------------------------
    def names(self, prefix: str) -> list[str]:
        """Structured names `prefix[1]`, `prefix[2]`, … in index order."""
        start = prefix + "["
        out = [n for n in self.vr if n.startswith(start)]
        return sorted(out, key=fmi_names.sort_key)

    def _refs(self, names: tuple[str, ...]) -> list[int]:
        refs = self._vrs.get(names)
        if refs is None:
            missing = [n for n in names if n not in self.vr]
            if missing:
                raise FmuError(
                    self.name, "lookup", 3, [f"{self.name} has no variable {missing[0]!r}"]
                )
            refs = self._vrs[names] = [self.vr[n] for n in names]
        return refs

    def _block(self, names: tuple[str, ...]) -> _Block:
        block = self._blocks.get(names)
        if block is None:
            block = self._blocks[names] = _Block(self._refs(names))
        return block

    def _raw(self, name: str, fn: Any, *args: Any) -> None:
        """Call an FMI function directly; a status worse than fmi2Warning raises FmuError."""
        self._mark = len(self.log)
        t0 = time.perf_counter()
        status = fn(self._component, *args)
        self.call_seconds += time.perf_counter() - t0
        if status > _WARNING:
            self._failed(name, status)

    def _failed(self, name: str, status: int) -> NoReturn:
        """FmuError for the call `name` that returned `status`, with the FMU's messages."""
        self._terminable = False
        raise FmuError(self.name, name, int(status), self.messages_since_mark())

    # -- typed access by name ---------------------------------------------------------------------
    def set_values(self, values: Mapping[str, Any]) -> None:
        """Set variables by name, one call per FMI type."""
        unknown = [k for k in values if k not in self.variables]
        if unknown:
            raise FmuError(self.name, "set", 3, [f"{self.name} has no variable {unknown[0]!r}"])
        by_type: dict[str, dict[str, Any]] = {}
        for k, v in values.items():
            by_type.setdefault(self.variables[k].type, {})[k] = v
        for kind, convert, setter in (
            ("Real", float, self.slave.setReal),
            ("Integer", int, self.slave.setInteger),
            ("Boolean", bool, self.slave.setBoolean),
            ("String", str, self.slave.setString),
        ):
            group = by_type.get(kind)
            if group:
                refs = [self.vr[k] for k in group]
                vals = [convert(v) for v in group.values()]
                self.call(f"fmi2Set{kind}", partial(setter, refs, vals))

    # -- the master's Slave calls ------------------------------------------------------------------
    @property
    def can_interpolate(self) -> bool:
        """canInterpolateInputs of the FMU's CoSimulation element."""
        return bool(self.md.coSimulation.canInterpolateInputs)

    @property
    def can_rollback(self) -> bool:
        """canGetAndSetFMUstate of the FMU's CoSimulation element."""
        return bool(self.md.coSimulation.canGetAndSetFMUstate)

    @property
    def can_vary_step(self) -> bool:
        """canHandleVariableCommunicationStepSize of the FMU's CoSimulation element."""
        return bool(self.md.coSimulation.canHandleVariableCommunicationStepSize)

    def get_state(self) -> Any:
        """fmi2GetFMUstate: a new state handle (free it with `free_state`)."""
        return self.call("fmi2GetFMUstate", self.slave.getFMUstate)

    def set_state(self, state: Any) -> None:
        """fmi2SetFMUstate."""
        self.call("fmi2SetFMUstate", lambda: self.slave.setFMUstate(state))

    def free_state(self, state: Any) -> None:
        """fmi2FreeFMUstate."""
        self.call("fmi2FreeFMUstate", lambda: self.slave.freeFMUstate(state))

    def setup(self, start_time: float) -> None:
        self.call("fmi2SetupExperiment", lambda: self.slave.setupExperiment(startTime=start_time))
        self.call("fmi2EnterInitializationMode", self.slave.enterInitializationMode)

    def set_parameters(self, values: Mapping[str, Any]) -> None:
        self.set_values(values)

    def exit_initialization(self) -> None:
        self.call("fmi2ExitInitializationMode", self.slave.exitInitializationMode)
        self._terminable = True

    # The three array calls of every step, each in one frame (their block, then `_raw`'s work
    # written out): the master makes eleven such calls per step.
    def set(self, names: tuple[str, ...], values: np.ndarray | list[float]) -> None:
        block = self._blocks.get(names) or self._block(names)
        block.view[:] = values
        self._mark = len(self.log)
        t0 = time.perf_counter()
        status = self._set_real(self._component, block.vrs, block.n, block.values)
        self.call_seconds += time.perf_counter() - t0
        if status > _WARNING:
            self._failed("fmi2SetReal", status)

    def get(self, names: tuple[str, ...]) -> np.ndarray:
        block = self._blocks.get(names) or self._block(names)
        self._mark = len(self.log)
        t0 = time.perf_counter()
        status = self._get_real(self._component, block.vrs, block.n, block.values)
        self.call_seconds += time.perf_counter() - t0
        if status > _WARNING:
            self._failed("fmi2GetReal", status)
        return block.view.copy()

    def set_rates(self, names: tuple[str, ...], values: np.ndarray) -> None:
        block = self._blocks.get(names) or self._block(names)
        block.view[:] = values
        self._mark = len(self.log)
        t0 = time.perf_counter()
        status = self._set_rates(self._component, block.vrs, block.n, block.orders, block.values)
        self.call_seconds += time.perf_counter() - t0
        if status > _WARNING:
            self._failed("fmi2SetRealInputDerivatives", status)

    def do_step(self, t: float, h: float) -> None:
        self._raw("fmi2DoStep", self._do_step, t, h, 1)

    def finish(self) -> None:
        """fmi2Terminate where FMI allows it, then free the instance (even when terminate
        fails)."""
        try:
            if self._terminable:
                self.call("fmi2Terminate", self.slave.terminate)
        finally:
            self.free()

    def free(self) -> None:
        """Free the instance and, when we extracted it, remove the unzipped folder."""
        try:
            self.slave.freeInstance()
        finally:
            self._release()

    def _release(self) -> None:
        _LIVE.pop(self._key, None)
        if self._own_dir:
            shutil.rmtree(self.unzip_dir, ignore_errors=True)
