"""The direct engine: a model (fmus/<model>/model.py) driven in-process, answering the master's
calls as its FMU does, with no FMI in between.

The FMU runs the same `Model` behind pythonfmu and the gateway, so the two engines compute the
same numbers bit for bit; the direct engine is the verification and performance baseline.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

from fmus.common.errors import ConfigError, InputError
from orchestrator.errors import CoSimError
from orchestrator.fmu.slave import LogRecord
from orchestrator.run.coupling import MODEL_CLASSES, sizes_of

if TYPE_CHECKING:
    from pathlib import Path

    import numpy as np

    from fmus.common.model import Model

LogSink = Callable[[LogRecord], None]


class InProcessSlave:
    """A model instance behind the master's Slave calls; errors become CoSimError as an FMU's
    fmi2Error would, warnings go to `sink` as an FMU's logged warnings do."""

    def __init__(self, model: Model, name: str, sink: LogSink | None = None) -> None:
        self.model = model
        self.name = name
        self.sink = sink
        self.n_agents = model.sizes["n"]
        self.call_seconds = 0.0
        self.can_interpolate = bool(model._accepts_rate.any())
        self._vrs: dict[tuple[str, ...], np.ndarray] = {}

    def _refs(self, names: tuple[str, ...]) -> np.ndarray:
        refs = self._vrs.get(names)
        if refs is None:
            refs = self._vrs[names] = self.model.layout.vrs(names)
        return refs

    def _guard(self, call: str, fn: Callable[[], Any]) -> Any:
        t0 = time.perf_counter()
        try:
            return fn()
        except (ConfigError, InputError) as exc:
            raise CoSimError(self.name, call, 3, [f"{self.name}: {exc}"]) from exc
        finally:
            self._flush()
            self.call_seconds += time.perf_counter() - t0

    def _flush(self) -> None:
        for msg in self.model.warnings:
            if self.sink is not None:
                self.sink(LogRecord(self.name, 1, "logStatusWarning", f"{self.name}: {msg}"))
        self.model.warnings.clear()

    def setup(self, start_time: float) -> None:
        self._guard("setup", lambda: self.model.setup(start_time))

    def set_parameters(self, values: Mapping[str, Any]) -> None:
        self._guard("set_parameters", lambda: self.model.set_parameters(values))

    def exit_initialization(self) -> None:
        self._guard("exit_initialization", self.model.initialize)

    def set(self, names: tuple[str, ...], values: np.ndarray | list[float]) -> None:
        self._guard("set", lambda: self.model.set_real(self._refs(names), values))

    def get(self, names: tuple[str, ...]) -> np.ndarray:
        return self._guard("get", lambda: self.model.get_real(self._refs(names)))

    def set_rates(self, names: tuple[str, ...], values: np.ndarray) -> None:
        refs = self._refs(names)
        self._guard("set_rates", lambda: self.model.set_real_input_derivatives(refs, values))

    def do_step(self, t: float, h: float) -> None:
        self._guard("do_step", lambda: self.model.step(t, h))

    # The model's own state functions, as the FMU's fmi2Get/SetFMUstate call them.
    can_rollback = True
    can_vary_step = True

    def get_state(self) -> Any:
        return self._guard("get_state", self.model.get_state)

    def set_state(self, state: Any) -> None:
        self._guard("set_state", lambda: self.model.set_state(state))

    def free_state(self, state: Any) -> None:
        pass

    def finish(self) -> None:
        pass


def direct_slave(
    name: str,
    n_agents: int,
    profile_points: int = 101,
    sink: LogSink | None = None,
    resources: Path | None = None,
) -> InProcessSlave:
    """The in-process slave `name` ("plant" or "agents") for n agents and K profile points."""
    model = MODEL_CLASSES[name](sizes_of(name, n_agents, profile_points), resources)
    return InProcessSlave(model, name, sink)
