"""The master algorithm, in libcosim's roles: an execution that owns the slaves, their coupling
and the clock, an algorithm that orders the calls of one step, observers that record, and
manipulators that inject changes. The loop never knows what is recorded or injected.

Time is a step counter: t_k = t0 + k·h. With step control (`orchestrator.run.control`) the
step varies and time counts ticks instead: t = t0 + K·tick, each step a whole number of ticks.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from orchestrator.errors import CoSimError

if TYPE_CHECKING:
    from collections.abc import Mapping

    from orchestrator.run.coupling import Coupling, Link


_UNSEEN: Any = object()


class Slave(Protocol):
    """The calls the master makes, by FMI variable name."""

    name: str
    n_agents: int
    call_seconds: float

    @property
    def can_interpolate(self) -> bool: ...

    @property
    def can_rollback(self) -> bool: ...
    @property
    def can_vary_step(self) -> bool: ...

    def setup(self, start_time: float) -> None: ...
    def exit_initialization(self) -> None: ...
    def set(self, names: tuple[str, ...], values: np.ndarray | list[float]) -> None: ...
    def set_parameters(self, values: Mapping[str, object]) -> None: ...
    def get(self, names: tuple[str, ...]) -> np.ndarray: ...
    def set_rates(self, names: tuple[str, ...], values: np.ndarray) -> None: ...
    def do_step(self, t: float, h: float) -> None: ...
    def get_state(self) -> object: ...
    def set_state(self, state: object) -> None: ...
    def free_state(self, state: object) -> None: ...
    def finish(self) -> None: ...


class Observer(Protocol):
    """Watches the execution; never changes it."""

    def started(self, execution: Execution) -> None: ...
    def stepped(self, execution: Execution, k: int) -> None: ...
    def finished(self, execution: Execution, error: CoSimError | None) -> None: ...


class Manipulator(Protocol):
    """Changes inputs or parameters at chosen steps, before the algorithm runs them."""

    def before_step(self, execution: Execution, t: float) -> None: ...


@dataclass
class SetValue:
    """Manipulator: from the first step with t ≥ at_time on, set `variable` of `slave`."""

    slave: str
    variable: str
    value: float
    at_time: float
    done: bool = False

    def before_step(self, execution: Execution, t: float) -> None:
        if not self.done and t >= self.at_time - 1e-12:
            execution.slaves[self.slave].set((self.variable,), [self.value])
            self.done = True


class Algorithm(Protocol):
    """Orders the calls of one communication step."""

    name: str

    def step(self, execution: Execution, t: float, h: float) -> None: ...


class GaussSeidel:
    """The slaves step one after the other in the coupling's order (the plant first); each gets
    the fresh outputs of those that stepped before it.

    With `interpolate` (where the FMUs can interpolate inputs), the master also gives input
    derivatives: inputs fed by a slave that has not stepped yet ramp with the slope of their
    last two values (the plant's u), inputs fed by one that has rise linearly from their value
    at t to the fresh value at t + h (the agents' y and w±) instead of holding it. The coupling
    error then drops from O(h) to O(h²).
    """

    name = "gauss-seidel"

    def __init__(self, interpolate: bool = True) -> None:
        self.interpolate = interpolate

    def plan(self, execution: Execution) -> tuple[tuple[Slave, tuple[Any, ...]], ...]:
        """Each slave in order with what its inputs get before it steps, (move, link) pairs:
        the same every step, so made once per execution."""
        plan = execution.plans.get(self)
        if plan is None:
            stepped: set[str] = set()
            out = []
            for name in execution.coupling.order:
                slave = execution.slaves[name]
                interpolate = self.interpolate and slave.can_interpolate
                moves: list[tuple[Any, Link]] = []
                for link in execution.coupling.into(name):
                    if link.src in stepped:
                        ramp = interpolate and link.derivative
                        moves.append((execution.ramp if ramp else execution.transfer, link))
                    elif interpolate and link.derivative:
                        moves.append((execution.extrapolate, link))
                out.append((slave, tuple(moves)))
                stepped.add(name)
            plan = execution.plans[self] = tuple(out)
        return plan

    def step(self, execution: Execution, t: float, h: float) -> None:
        for slave, moves in self.plan(execution):
            for move, link in moves:
                move(link)
            slave.do_step(t, h)
        execution.exchange()


class Jacobi:
    """Every slave steps from the values at t; they exchange at t + h.

    With `interpolate`, each FMU's inputs ramp with the slope of their last two values.
    """

    name = "jacobi"

    def __init__(self, interpolate: bool = True) -> None:
        self.interpolate = interpolate

    def step(self, execution: Execution, t: float, h: float) -> None:
        for name in execution.coupling.order:
            if self.interpolate and execution.slaves[name].can_interpolate:
                for link in execution.coupling.into(name):
                    if link.derivative:
                        execution.extrapolate(link)
        for name in execution.coupling.order:
            execution.slaves[name].do_step(t, h)
        execution.exchange()


#: The algorithms by the scenario's `scheme`.
ALGORITHMS: dict[str, type[GaussSeidel] | type[Jacobi]] = {
    GaussSeidel.name: GaussSeidel,
    Jacobi.name: Jacobi,
}


@dataclass
class Execution:
    """Owns the slaves, their coupling and the clock; runs initialisation, then n_steps of the
    algorithm, or with `control` the steps that control chooses up to the same stop time."""

    slaves: dict[str, Slave]
    coupling: Coupling
    start_time: float
    step_size: float
    n_steps: int
    algorithm: Algorithm
    observers: list[Observer] = field(default_factory=list)
    manipulators: list[Manipulator] = field(default_factory=list)
    #: picks each step and rolls rejected ones back (orchestrator.run.control.StepController)
    control: Any = None
    steps_done: int = 0
    wall_seconds: float = 0.0
    #: the end of the last accepted step [s] (what the observers record)
    now: float = 0.0
    #: the step being taken [s] (inputs ramp over it)
    h: float = 0.0
    #: the time between the last two exchanges [s] (inputs extrapolate with it)
    h_previous: float = 0.0
    #: what is read of each slave after every exchange (what the observers record): read in
    #: the exchange's own get from that slave where nothing set later can change it
    watched: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    #: what an algorithm prepares once per execution (GaussSeidel.plan), by algorithm
    plans: dict[Any, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.coupling = self.coupling.fresh()
        self.now = self.start_time
        self.h = self.h_previous = self.step_size
        # link index → (slave, the names its get reads, where the watched ones are in them)
        self._reads: dict[int, tuple[str, tuple[str, ...], np.ndarray]] = {}
        for slave, names in self.watched.items():
            i = self.coupling.read_with(slave, names)
            if i is not None:
                own = self.coupling.links[i].src_names
                both = own + tuple(n for n in names if n not in own)
                self._reads[i] = (slave, both, np.array([both.index(n) for n in names]))
        #: the watched values of the last exchange, by slave (none while a step is under way)
        self._watched_values: dict[str, np.ndarray] = {}
        self._picks: dict[tuple[str, tuple[str, ...]], np.ndarray | None] = {}

    @property
    def stop_time(self) -> float:
        """t0 + n_steps·h [s]."""
        return self.time(self.n_steps)

    def time(self, k: int) -> float:
        """t_k = t0 + k·h [s]."""
        return self.start_time + k * self.step_size

    # -- moving values along a link --------------------------------------------------------------
    def transfer(self, link: Link, reading: tuple[str, ...] | None = None) -> np.ndarray:
        """Copy the source outputs to the destination inputs; returns the values read: the
        link's own, or `reading` (the link's names first, then more of the source's)."""
        values = self.slaves[link.src].get(link.src_names if reading is None else reading)
        own = values if reading is None else values[: len(link.src_names)]
        self.slaves[link.dst].set(link.dst_names, own)
        link.remember(own)
        return values

    def extrapolate(self, link: Link) -> None:
        """Give the destination inputs the slope of the last two transferred values (a
        second-order extrapolation over the coming step; zero before two exchanges differ)."""
        assert link.last is not None and link.previous is not None
        self.slaves[link.dst].set_rates(
            link.dst_names, (link.last - link.previous) / self.h_previous
        )

    def ramp(self, link: Link) -> None:
        """Keep the destination inputs at their last values and give them the slope to the
        source's outputs now, over h (fmi2SetRealInputDerivatives: a first-order hold)."""
        assert link.last is not None
        values = self.slaves[link.src].get(link.src_names)
        self.slaves[link.dst].set_rates(link.dst_names, (values - link.last) / self.h)

    def exchange(self) -> None:
        """Every link, in the order of the direct feedthroughs (θ → y, w± → u); the watched
        values come with the links' gets where they can."""
        self._watched_values.clear()
        for i, link in enumerate(self.coupling.links):
            read = self._reads.get(i)
            if read is None:
                self.transfer(link)
            else:
                slave, both, picks = read
                self._watched_values[slave] = self.transfer(link, both)[picks]

    def read(self, slave: str, names: tuple[str, ...]) -> np.ndarray:
        """The values of `names` of `slave` now: from the last exchange where they came with
        it (watched, and nothing changed since), else by a get."""
        values = self._watched_values.get(slave)
        if values is not None:
            key = (slave, names)
            picks = self._picks.get(key, _UNSEEN)
            if picks is _UNSEEN:
                watched = self.watched[slave]
                picks = self._picks[key] = (
                    np.array([watched.index(n) for n in names])
                    if all(n in watched for n in names)
                    else None
                )
            if picks is not None:
                return values[picks]
        return self.slaves[slave].get(names)

    def initialize(self, max_passes: int = 10) -> None:
        """Exchange in initialisation mode until the t0 outputs stop changing, then leave it."""
        previous = None
        for _ in range(max_passes):
            self.exchange()
            now = np.concatenate([self.slaves[k.src].get(k.src_names) for k in self.coupling.links])
            if previous is not None and np.array_equal(now, previous):
                break
            previous = now
        else:
            raise CoSimError(
                "master",
                "initialisation",
                3,
                [f"outputs still change after {max_passes} exchanges"],
            )
        for slave in self.slaves.values():
            slave.exit_initialization()
        # Leaving initialisation may rebuild a core: exchange once more at t0.
        self.exchange()

    def attempt(self, t: float, h: float) -> None:
        """One step of the algorithm from t over h, after the manipulators' changes."""
        self._watched_values.clear()  # the step changes them
        for man in self.manipulators:
            man.before_step(self, t)
        self.h = h
        self.algorithm.step(self, t, h)

    def accept(self, count: int, now: float, h: float) -> None:
        """The step of h that ended at `now` stands (the count-th): the observers see it."""
        self.steps_done = count
        self.now = now
        self.h_previous = h
        for obs in self.observers:
            obs.stepped(self, count)

    def run(self) -> CoSimError | None:
        """Initialise and step; on a CoSimError stop there and return it (observers keep data)."""
        t0 = time.perf_counter()
        error: CoSimError | None = None
        try:
            self.initialize()
            for obs in self.observers:
                obs.started(self)
            if self.control is not None:
                self.control.run(self)
            else:
                for k in range(self.n_steps):
                    self.attempt(self.time(k), self.step_size)
                    self.accept(k + 1, self.time(k + 1), self.step_size)
        except CoSimError as exc:
            error = exc
        self.wall_seconds = time.perf_counter() - t0
        for obs in self.observers:
            obs.finished(self, error)
        return error
