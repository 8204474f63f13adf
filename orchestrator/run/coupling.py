"""The wiring of the two FMUs: one table of connections, from which the exchange links, the
stepping order, the checks and the exports are all derived.

`CONNECTIONS` is shared/interface.md's table, per agent i. `Coupling.of` expands it for n agents
and orders it by the direct feedthroughs the models declare (an output is exchanged after the
inputs it depends on), then groups consecutive connections between the same two slaves into
`Link`s that move one block of values per get/set call.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple

from fmus.agents.model import AgentsModel
from fmus.common import names
from fmus.common.model import Layout, Model
from fmus.plant.model import PlantModel

if TYPE_CHECKING:
    from collections.abc import Mapping, Sequence

    import numpy as np


class Connection(NamedTuple):
    """src.src_var[i] → dst.dst_var[i] for every agent i (array variables of size n)."""

    src: str
    src_var: str
    dst: str
    dst_var: str


#: shared/interface.md: the connections between the FMUs, for each agent i = 1..n.
CONNECTIONS: tuple[Connection, ...] = (
    Connection("agents", "theta", "plant", "theta"),
    Connection("agents", "theta_dot", "plant", "theta_dot"),
    Connection("agents", "u", "plant", "u"),
    Connection("plant", "y", "agents", "y"),
    Connection("plant", "w_minus", "agents", "w_minus"),
    Connection("plant", "w_plus", "agents", "w_plus"),
)

#: The coupled system's own outputs (an exported system declares and connects them): ‖w‖,
#: and per agent θ, u and y.
SYSTEM_OUTPUTS: tuple[tuple[str, str], ...] = (
    ("plant", "w_norm"),
    ("agents", "theta"),
    ("agents", "u"),
    ("plant", "y"),
)

#: Parameters both models hold that are each model's own numerics (its internal step and the
#: limit on its work per call): they may differ.
OWN_NUMERICS = frozenset({"dt_max", "max_internal_steps"})


def _parameters(model: type[Model]) -> set[str]:
    return {v.name for v in model.variables if v.causality == "parameter"}


#: Parameters both models hold that must agree, from the two tables: every one but their own
#: numerics (today l, the domain of the walls, and eps, the sensor box's half-width).
SHARED_PARAMETERS: tuple[str, ...] = tuple(
    sorted((_parameters(PlantModel) & _parameters(AgentsModel)) - OWN_NUMERICS)
)

#: The model of each slave name, in the order Gauss–Seidel steps them.
MODEL_CLASSES: dict[str, type[Model]] = {"plant": PlantModel, "agents": AgentsModel}


def sizes_of(slave: str, n_agents: int, profile_points: int) -> dict[str, int]:
    """The sizes a slave's model is built with."""
    return {"n": n_agents, "K": profile_points} if slave == "plant" else {"n": n_agents}


@dataclass
class Link:
    """One group of connections from one slave to another, moved as one block.

    `last` and `previous` are the last two values transferred (for extrapolation).
    """

    src: str
    dst: str
    src_names: tuple[str, ...]
    dst_names: tuple[str, ...]
    #: the destination inputs accept first derivatives (all of them, or none)
    derivative: bool
    last: np.ndarray | None = None
    previous: np.ndarray | None = None

    def remember(self, values: np.ndarray) -> None:
        """Keep `values` as the last transferred ones."""
        self.previous = self.last if self.last is not None else values
        self.last = values


@dataclass(frozen=True)
class Coupling:
    """The expanded connections: the slaves' stepping order and the links in exchange order."""

    order: tuple[str, ...]
    links: tuple[Link, ...]
    #: per slave, what each of its Real outputs depends on directly (input bases): which
    #: later sets can change a value read earlier in the exchange (empty: any set can)
    depends: Mapping[str, Mapping[str, frozenset[str]]] = field(default_factory=dict)

    @classmethod
    def of(
        cls,
        layouts: Mapping[str, Layout],
        connections: Sequence[Connection] = CONNECTIONS,
        order: Sequence[str] | None = None,
    ) -> Coupling:
        """Expand `connections` for the slaves' layouts and order them by feedthrough.

        A connection a → b must be exchanged before a connection c → d when c's source output
        depends directly on a's destination input; among those free to go next, one between
        the same two slaves as the last is preferred, so each link moves one block. A loop of
        such dependencies is refused.
        """
        n = _agents(layouts)
        for c in connections:
            _check(c, layouts)
        done: list[Connection] = []
        pending = list(connections)
        while pending:
            ready = [c for c in pending if not _waits(c, pending, layouts)]
            if not ready:
                loop = ", ".join(f"{c.src}.{c.src_var} → {c.dst}.{c.dst_var}" for c in pending)
                raise ValueError(f"the connections form an algebraic loop: {loop}")
            # Keep connections between the same two slaves together (one block per link).
            same = [c for c in ready if done and (c.src, c.dst) == (done[-1].src, done[-1].dst)]
            chosen = (same or ready)[0]
            done.append(chosen)
            pending.remove(chosen)
        links: list[Link] = []
        for c in done:
            src = names.indexed(c.src_var, n)
            dst = names.indexed(c.dst_var, n)
            deriv = layouts[c.dst].var(c.dst_var).derivative
            last = links[-1] if links else None
            if last is not None and (last.src, last.dst, last.derivative) == (c.src, c.dst, deriv):
                last.src_names += src
                last.dst_names += dst
            else:
                links.append(Link(c.src, c.dst, src, dst, deriv))
        depends = {
            slave: {
                e.name: frozenset(d.input for d in e.var.depends)
                for e in layout.elements
                if e.var.causality == "output"
            }
            for slave, layout in layouts.items()
        }
        return cls(tuple(order or layouts), tuple(links), depends)

    def read_with(self, slave: str, outputs: Sequence[str]) -> int | None:
        """The index of the exchange's last link that reads `slave`, if `outputs` (element
        names) can be read together with it: no later link of the exchange sets an input of
        `slave` that one of them depends on. None otherwise (they are read after it)."""
        reads = [i for i, k in enumerate(self.links) if k.src == slave]
        deps = self.depends.get(slave, {})
        if not reads or not all(n in deps for n in outputs):
            return None
        later = {
            names.split(d)[0]
            for k in self.links[reads[-1] + 1 :]
            if k.dst == slave
            for d in k.dst_names
        }
        return None if any(deps[n] & later for n in outputs) else reads[-1]

    def fresh(self) -> Coupling:
        """A copy with no transferred values remembered (one per execution)."""
        return Coupling(
            self.order,
            tuple(Link(k.src, k.dst, k.src_names, k.dst_names, k.derivative) for k in self.links),
            self.depends,
        )

    def into(self, slave: str) -> tuple[Link, ...]:
        """The links whose destination is `slave` (found once per slave: asked every step)."""
        found = self._into.get(slave)
        if found is None:
            found = self._into[slave] = tuple(k for k in self.links if k.dst == slave)
        return found

    @functools.cached_property
    def _into(self) -> dict[str, tuple[Link, ...]]:
        return {}

    def element_connections(self) -> list[tuple[str, str, str, str]]:
        """Every connection per element: (src, src name, dst, dst name), in exchange order."""
        return [
            (k.src, s, k.dst, d)
            for k in self.links
            for s, d in zip(k.src_names, k.dst_names, strict=True)
        ]


def _check(c: Connection, layouts: Mapping[str, Layout]) -> None:
    """A connection joins an output to an input of the same shape (ValueError if not)."""
    try:
        src, dst = layouts[c.src].var(c.src_var), layouts[c.dst].var(c.dst_var)
    except (KeyError, StopIteration):
        raise ValueError(f"{c.src}.{c.src_var} → {c.dst}.{c.dst_var}: no such variable") from None
    if (src.causality, dst.causality) != ("output", "input") or src.shape != dst.shape:
        raise ValueError(
            f"{c.src}.{c.src_var} → {c.dst}.{c.dst_var}: a connection joins an output to an "
            f"input of the same shape, not {src.causality} {src.shape} to {dst.causality} "
            f"{dst.shape}"
        )


def _agents(layouts: Mapping[str, Layout]) -> int:
    counts = {layout.sizes["n"] for layout in layouts.values()}
    if len(counts) != 1:
        raise ValueError(f"the slaves are built for different numbers of agents: {sorted(counts)}")
    return counts.pop()


def _waits(c: Connection, pending: Sequence[Connection], layouts: Mapping[str, Layout]) -> bool:
    """c's source output depends directly on an input another pending connection feeds."""
    deps = {d.input for d in layouts[c.src].var(c.src_var).depends}
    return any(o is not c and o.dst == c.src and o.dst_var in deps for o in pending)


def layouts_for(n_agents: int, profile_points: int) -> dict[str, Layout]:
    """The layouts of both models for a case's sizes."""
    return {
        name: Layout.of(model.variables, sizes_of(name, n_agents, profile_points))
        for name, model in MODEL_CLASSES.items()
    }


def recorded_variables(layouts: Mapping[str, Layout]) -> dict[str, tuple[str, ...]]:
    """What the recorder records of each slave: every Real output, in table order."""
    return {name: layout.names_of("output", "Real") for name, layout in layouts.items()}
