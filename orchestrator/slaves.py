"""What the master steps: FMUs through fmpy, or the numerics cores in-process (direct engine).

Both kinds answer the same calls by FMI variable name, so one master loop drives either.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from fmus.agents.core import AgentsCore
from fmus.agents.params import agents_config, agents_parameters
from fmus.common.errors import ConfigError, InputError
from fmus.common.paper import paper_positions
from fmus.common.params import merged
from fmus.plant.core import PlantCore
from fmus.plant.params import PLANT_PARAMETERS, plant_config
from orchestrator.errors import CoSimError
from orchestrator.fmi import FmuInstance, LogRecord

_INDEXED = re.compile(r"^(\w+)\[(\d+)\]$")

LogSink = Callable[[LogRecord], None]


class Slave(Protocol):
    """The calls the master makes, by FMI variable name."""

    name: str
    n_agents: int
    call_seconds: float
    can_interpolate: bool

    def setup(self, start_time: float) -> None: ...
    def exit_initialization(self) -> None: ...
    def set(self, names: tuple[str, ...], values: np.ndarray | list[float]) -> None: ...
    def set_parameters(self, values: Mapping[str, Any]) -> None: ...
    def get(self, names: tuple[str, ...]) -> np.ndarray: ...
    def set_rates(self, names: tuple[str, ...], values: np.ndarray) -> None: ...
    def do_step(self, t: float, h: float) -> None: ...
    def finish(self) -> None: ...


class FmuSlave:
    """An FMU through fmpy's FMU2Slave, with value references cached per list of names.

    With `unzip_dir` an existing extraction of the FMU is used (and kept when the slave is
    finished); without it the FMU is extracted into a temporary folder removed on finish.
    """

    def __init__(
        self,
        path: Path,
        name: str,
        sink: LogSink | None = None,
        unzip_dir: Path | None = None,
    ) -> None:
        self.name = name
        self.fmu = FmuInstance(path, name, logging_on=True, sink=sink, unzip_dir=unzip_dir)
        self.n_agents = len(self.fmu.names("theta"))
        self.call_seconds = 0.0
        self._vrs: dict[tuple[str, ...], list[int]] = {}
        # FMI 2.0 allows fmi2Terminate only once initialised and not after an error (the
        # gateway refuses it otherwise); free alone is the way out then.
        self._terminable = False

    def _refs(self, names: tuple[str, ...]) -> list[int]:
        refs = self._vrs.get(names)
        if refs is None:
            missing = [n for n in names if n not in self.fmu.vr]
            if missing:
                raise CoSimError(self.name, "lookup", 3, [f"no variable {missing[0]!r}"])
            refs = self._vrs[names] = [self.fmu.vr[n] for n in names]
        return refs

    def _timed(self, call: str, fn: Callable[[], Any]) -> Any:
        t0 = time.perf_counter()
        try:
            return self.fmu.call(call, fn)
        except CoSimError:
            self._terminable = False
            raise
        finally:
            self.call_seconds += time.perf_counter() - t0

    def setup(self, start_time: float) -> None:
        self._timed(
            "fmi2SetupExperiment", lambda: self.fmu.slave.setupExperiment(startTime=start_time)
        )
        self._timed("fmi2EnterInitializationMode", self.fmu.slave.enterInitializationMode)

    def set_parameters(self, values: Mapping[str, Any]) -> None:
        self.fmu.set(dict(values))

    def exit_initialization(self) -> None:
        self._timed("fmi2ExitInitializationMode", self.fmu.slave.exitInitializationMode)
        self._terminable = True

    def set(self, names: tuple[str, ...], values: np.ndarray | list[float]) -> None:
        refs = self._refs(names)
        vals = [float(v) for v in values]
        self._timed("fmi2SetReal", lambda: self.fmu.slave.setReal(refs, vals))

    def get(self, names: tuple[str, ...]) -> np.ndarray:
        refs = self._refs(names)
        return np.array(self._timed("fmi2GetReal", lambda: self.fmu.slave.getReal(refs)))

    @property
    def can_interpolate(self) -> bool:
        """canInterpolateInputs of the FMU's CoSimulation element."""
        return bool(self.fmu.md.coSimulation.canInterpolateInputs)

    def set_rates(self, names: tuple[str, ...], values: np.ndarray) -> None:
        refs = self._refs(names)
        vals = [float(v) for v in values]
        self._timed(
            "fmi2SetRealInputDerivatives",
            lambda: self.fmu.slave.setRealInputDerivatives(refs, [1] * len(refs), vals),
        )

    def do_step(self, t: float, h: float) -> None:
        self._timed("fmi2DoStep", lambda: self.fmu.slave.doStep(t, h))

    def finish(self) -> None:
        try:
            if self._terminable:
                self.fmu.call("fmi2Terminate", self.fmu.slave.terminate)
        finally:
            self.fmu.free()


class _DirectBase:
    """Shared name handling of the in-process slaves: errors become CoSimError like an FMU's."""

    name: str
    params: dict[str, Any]

    def __init__(self, name: str, n_agents: int, sink: LogSink | None) -> None:
        self.name = name
        self.n_agents = n_agents
        self.sink = sink
        self.call_seconds = 0.0
        self.start_time = 0.0
        self.arrays: dict[str, np.ndarray] = {}
        self._parsed: dict[str, tuple[str, int]] = {}

    def _index(self, name: str) -> tuple[str, int]:
        hit = self._parsed.get(name)
        if hit is None:
            m = _INDEXED.match(name)
            hit = self._parsed[name] = (m.group(1), int(m.group(2)) - 1) if m else (name, -1)
        return hit

    def _guard(self, call: str, fn: Callable[[], Any]) -> Any:
        t0 = time.perf_counter()
        try:
            return fn()
        except (ConfigError, InputError) as exc:
            raise CoSimError(self.name, call, 3, [f"{self.name}: {exc}"]) from exc
        finally:
            self.call_seconds += time.perf_counter() - t0

    def _warn(self, messages: list[str]) -> None:
        for msg in messages:
            if self.sink is not None:
                self.sink(LogRecord(self.name, 1, "logStatusWarning", f"{self.name}: {msg}"))

    def setup(self, start_time: float) -> None:
        self.start_time = float(start_time)

    def set_parameters(self, values: Mapping[str, Any]) -> None:
        self.params.update(values)

    def set(self, names: tuple[str, ...], values: np.ndarray | list[float]) -> None:
        for name, v in zip(names, values, strict=True):
            base, i = self._index(name)
            if base in self.arrays and i >= 0:
                self.arrays[base][i] = v
            else:
                raise CoSimError(self.name, "set", 3, [f"{name!r} is not an input"])
        self._inputs_changed({self._index(n)[0] for n in names})

    can_interpolate = False

    def set_rates(self, names: tuple[str, ...], values: np.ndarray) -> None:
        raise CoSimError(self.name, "set_rates", 3, [f"{self.name} cannot interpolate inputs"])

    def finish(self) -> None:
        pass

    def _inputs_changed(self, bases: set[str]) -> None:
        pass


class DirectPlant(_DirectBase):
    """fmus.plant.core in-process, behaving as the plant FMU does."""

    def __init__(
        self,
        n_agents: int,
        n_profile: int,
        name: str = "plant",
        sink: LogSink | None = None,
        base_dir: Path | None = None,
    ) -> None:
        super().__init__(name, n_agents, sink)
        self.n_profile = n_profile
        self.base_dir = base_dir
        self.params: dict[str, Any] = {}
        self.arrays = {
            "theta": np.array(paper_positions(n_agents)),
            "theta_dot": np.zeros(n_agents),
            "u": np.zeros(n_agents),
        }
        self.u_rate = np.zeros(n_agents)
        self.core: PlantCore | None = None
        self._out = None

    can_interpolate = True

    def set_rates(self, names: tuple[str, ...], values: np.ndarray) -> None:
        for name, v in zip(names, values, strict=True):
            base, i = self._index(name)
            if base != "u":
                raise CoSimError(self.name, "set_rates", 3, [f"{name!r} cannot be interpolated"])
            self.u_rate[i] = v

    def _ensure(self) -> PlantCore:
        if self.core is None:
            cfg = plant_config(
                merged(PLANT_PARAMETERS, self.params, ""),
                self.n_agents,
                self.n_profile,
                self.base_dir,
            )
            self.core = PlantCore(cfg, self.start_time)
            self._warn(self.core.set_positions(self.arrays["theta"]))
        return self.core

    def _inputs_changed(self, bases: set[str]) -> None:
        if "theta" in bases and self.core is not None:
            self._warn(self._guard("set", lambda: self.core.set_positions(self.arrays["theta"])))
            self._out = None

    def exit_initialization(self) -> None:
        self._guard("exit_initialization", self._ensure)

    def get(self, names: tuple[str, ...]) -> np.ndarray:
        def read() -> np.ndarray:
            core = self._ensure()
            if self._out is None:
                self._out = core.outputs()
            out = self._out
            vals = []
            for name in names:
                base, i = self._index(name)
                if base == "w_norm":
                    vals.append(out.w_norm)
                elif base in ("y", "w_minus", "w_plus", "w_profile"):
                    vals.append(getattr(out, base)[i])
                else:
                    vals.append(float(self.params.get(name, np.nan)))
            return np.array(vals)

        return self._guard("get", read)

    def do_step(self, t: float, h: float) -> None:
        a = self.arrays
        warnings = self._guard(
            "do_step",
            lambda: self.core.step(t, h, a["theta"], a["theta_dot"], a["u"], self.u_rate),
        )
        self.u_rate[:] = 0.0  # input derivatives hold for one step, as in the FMU
        self._out = None
        self._warn(warnings)


class DirectAgents(_DirectBase):
    """fmus.agents.core in-process, behaving as the agents FMU does."""

    def __init__(self, n_agents: int, name: str = "agents", sink: LogSink | None = None) -> None:
        super().__init__(name, n_agents, sink)
        self.params: dict[str, Any] = {}
        self.arrays = {k: np.zeros(n_agents) for k in ("y", "w_minus", "w_plus")}
        self.rates = {k: np.zeros(n_agents) for k in ("y", "w_minus", "w_plus")}
        self.core: AgentsCore | None = None
        self._out = None

    def _ensure(self) -> AgentsCore:
        if self.core is None:
            params = merged(agents_parameters(self.n_agents), self.params, "")
            self.core = AgentsCore(agents_config(params, self.n_agents))
        return self.core

    def _inputs_changed(self, bases: set[str]) -> None:
        self._out = None

    def exit_initialization(self) -> None:
        self._guard("exit_initialization", self._ensure)

    def get(self, names: tuple[str, ...]) -> np.ndarray:
        def read() -> np.ndarray:
            core = self._ensure()
            if self._out is None:
                a = self.arrays
                self._out = core.outputs(a["y"], a["w_minus"], a["w_plus"])
            vals = []
            for name in names:
                base, i = self._index(name)
                if base in ("theta", "theta_dot", "u", "f"):
                    vals.append(getattr(self._out, base)[i])
                else:
                    vals.append(float(self.params.get(name, np.nan)))
            return np.array(vals)

        return self._guard("get", read)

    can_interpolate = True

    def set_rates(self, names: tuple[str, ...], values: np.ndarray) -> None:
        for name, v in zip(names, values, strict=True):
            base, i = self._index(name)
            self.rates[base][i] = v

    def do_step(self, t: float, h: float) -> None:
        a, r = self.arrays, self.rates
        rates = (r["y"], r["w_minus"], r["w_plus"])
        warnings = self._guard(
            "do_step", lambda: self.core.step(h, a["y"], a["w_minus"], a["w_plus"], rates)
        )
        for v in r.values():  # input derivatives hold for one step, as in the FMU
            v[:] = 0.0
        self._out = None
        self._warn(warnings)
