"""The master algorithm, in libcosim's roles: an execution that owns the slaves and the clock,
an algorithm that orders the calls of one step, observers that record, and manipulators that
inject changes. The loop never knows what is recorded or injected.

Time is a step counter: t_k = t0 + k·h.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from orchestrator.errors import CoSimError
from orchestrator.slaves import Slave

#: The interface.md connections, per agent i: (from, variable, to, variable).
CONNECTIONS = (
    ("agents", "theta", "plant", "theta"),
    ("agents", "theta_dot", "plant", "theta_dot"),
    ("agents", "u", "plant", "u"),
    ("plant", "y", "agents", "y"),
    ("plant", "w_minus", "agents", "w_minus"),
    ("plant", "w_plus", "agents", "w_plus"),
)


def indexed(base: str, n: int) -> tuple[str, ...]:
    """base[1], …, base[n]."""
    return tuple(f"{base}[{i + 1}]" for i in range(n))


class Link:
    """One group of connections, read and written as a block."""

    def __init__(
        self, src: str, src_vars: tuple[str, ...], dst: str, dst_vars: tuple[str, ...], n: int
    ) -> None:
        self.src, self.dst = src, dst
        self.src_names = tuple(nm for v in src_vars for nm in indexed(v, n))
        self.dst_names = tuple(nm for v in dst_vars for nm in indexed(v, n))

    def transfer(self, slaves: dict[str, Slave]) -> np.ndarray:
        """Copy the source outputs to the destination inputs; returns the values."""
        values = slaves[self.src].get(self.src_names)
        slaves[self.dst].set(self.dst_names, values)
        self.previous = getattr(self, "last", values)
        self.last = values
        return values

    def extrapolate(self, slaves: dict[str, Slave], h: float) -> None:
        """Give the destination inputs the slope of the last two exchanged values (a second-
        order extrapolation over the coming step; zero before two exchanges differ)."""
        slaves[self.dst].set_rates(self.dst_names, (self.last - self.previous) / h)

    def ramp(self, slaves: dict[str, Slave], h: float) -> None:
        """Keep the destination inputs at their last values and give them the slope to the
        source's outputs now, over h (fmi2SetRealInputDerivatives: a first-order hold)."""
        values = slaves[self.src].get(self.src_names)
        slaves[self.dst].set_rates(self.dst_names, (values - self.last) / h)


class Observer(Protocol):
    """Watches the execution; never changes it."""

    def started(self, execution: Execution) -> None: ...
    def stepped(self, execution: Execution, k: int) -> None: ...
    def finished(self, execution: Execution, error: CoSimError | None) -> None: ...


class Manipulator(Protocol):
    """Changes inputs or parameters at chosen steps, before the algorithm runs them."""

    def before_step(self, execution: Execution, k: int) -> None: ...


@dataclass
class SetValue:
    """Manipulator: from the first step with t ≥ at_time on, set `variable` of `slave`."""

    slave: str
    variable: str
    value: float
    at_time: float
    done: bool = False

    def before_step(self, execution: Execution, k: int) -> None:
        if not self.done and execution.time(k) >= self.at_time - 1e-12:
            execution.slaves[self.slave].set((self.variable,), [self.value])
            self.done = True


class Algorithm(Protocol):
    """Orders the calls of one communication step."""

    name: str

    def step(self, execution: Execution, k: int) -> None: ...


class GaussSeidel:
    """Plant first from θ(t), θ'(t), u(t); the agents then step with y(t+h), w±(t+h).

    With `interpolate` (where the FMUs can interpolate inputs), the master also gives input
    derivatives: the plant's u ramps with the slope of its last two values, and the agents see
    y and w± rise linearly from their values at t to the plant's fresh values at t + h,
    instead of holding them. The coupling error then drops from O(h) to O(h²).
    """

    name = "gauss-seidel"

    def __init__(self, interpolate: bool = True) -> None:
        self.interpolate = interpolate

    def step(self, execution: Execution, k: int) -> None:
        t, h = execution.time(k), execution.step_size
        slaves = execution.slaves
        if self.interpolate and slaves["plant"].can_interpolate:
            execution.actuation.extrapolate(slaves, h)
        slaves["plant"].do_step(t, h)
        if self.interpolate and slaves["agents"].can_interpolate:
            execution.sensing.ramp(slaves, h)
        else:
            execution.sensing.transfer(slaves)
        slaves["agents"].do_step(t, h)
        execution.exchange()


class Jacobi:
    """Both step from the values at t; they exchange at t + h.

    With `interpolate`, each FMU's inputs ramp with the slope of their last two values.
    """

    name = "jacobi"

    def __init__(self, interpolate: bool = True) -> None:
        self.interpolate = interpolate

    def step(self, execution: Execution, k: int) -> None:
        t, h = execution.time(k), execution.step_size
        slaves = execution.slaves
        if self.interpolate and slaves["plant"].can_interpolate:
            execution.actuation.extrapolate(slaves, h)
        if self.interpolate and slaves["agents"].can_interpolate:
            execution.sensing.extrapolate(slaves, h)
        slaves["plant"].do_step(t, h)
        slaves["agents"].do_step(t, h)
        execution.exchange()


@dataclass
class Execution:
    """Owns the two slaves and the clock; runs initialisation, then n_steps of the algorithm."""

    slaves: dict[str, Slave]
    start_time: float
    step_size: float
    n_steps: int
    algorithm: Algorithm
    observers: list[Observer] = field(default_factory=list)
    manipulators: list[Manipulator] = field(default_factory=list)
    steps_done: int = 0
    wall_seconds: float = 0.0

    def __post_init__(self) -> None:
        n = self.slaves["plant"].n_agents
        self.positions = Link("agents", ("theta", "theta_dot"), "plant", ("theta", "theta_dot"), n)
        self.sensing = Link(
            "plant", ("y", "w_minus", "w_plus"), "agents", ("y", "w_minus", "w_plus"), n
        )
        self.actuation = Link("agents", ("u",), "plant", ("u",), n)

    def time(self, k: int) -> float:
        """t_k = t0 + k·h [s]."""
        return self.start_time + k * self.step_size

    def exchange(self) -> None:
        """All connections, in the order of the direct feedthroughs: θ → y, w± → u."""
        self.positions.transfer(self.slaves)
        self.sensing.transfer(self.slaves)
        self.actuation.transfer(self.slaves)

    def initialize(self, max_passes: int = 10) -> None:
        """Exchange in initialisation mode until the t0 outputs stop changing, then leave it."""
        previous = None
        for _ in range(max_passes):
            self.exchange()
            now = np.concatenate(
                [
                    self.slaves["agents"].get(self.positions.src_names),
                    self.slaves["plant"].get(self.sensing.src_names),
                    self.slaves["agents"].get(self.actuation.src_names),
                ]
            )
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

    def run(self) -> CoSimError | None:
        """Initialise and step; on a CoSimError stop there and return it (observers keep data)."""
        t0 = time.perf_counter()
        error: CoSimError | None = None
        try:
            self.initialize()
            for obs in self.observers:
                obs.started(self)
            for k in range(self.n_steps):
                for man in self.manipulators:
                    man.before_step(self, k)
                self.algorithm.step(self, k)
                self.steps_done = k + 1
                for obs in self.observers:
                    obs.stepped(self, k + 1)
        except CoSimError as exc:
            error = exc
        self.wall_seconds = time.perf_counter() - t0
        for obs in self.observers:
            obs.finished(self, error)
        return error
