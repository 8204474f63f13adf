"""The designs of a sweep: a validated plan (orchestrator/config/sweep.py) becomes samples, each
a validated `Case` with a deterministic run id, or the reason it cannot run.

Factorial designs take the cartesian product of the value lists (the last parameter varies
fastest); Latin hypercube designs come from scipy.stats.qmc, seeded.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.stats import qmc

from fmus.common import names
from fmus.common.errors import ConfigError
from orchestrator.config.scenario import (
    Case,
    Limits,
    MasterSettings,
    ScenarioError,
    expand_agents,
    resolve_case,
)
from orchestrator.config.sweep import (
    COSTS,
    DESIGNS,
    MAX_RUNS,
    Param,
    Plan,
    SweepError,
    format_value,
    read_plan,
    short_value,
)

if TYPE_CHECKING:
    from collections.abc import Iterable
    from pathlib import Path

__all__ = [
    "COSTS",
    "DESIGNS",
    "Param",
    "Sample",
    "Sweep",
    "SweepError",
    "load_sweep",
    "short_value",
]


@dataclass(frozen=True)
class Sample:
    """One run of the design: its values, and the validated case or why it is invalid."""

    index: int
    run_id: str
    values: dict[str, Any]
    case: Case | None
    error: str | None


@dataclass(frozen=True)
class Sweep(Plan):
    """A loaded sweep file (its validated plan) with every sample resolved."""

    samples: tuple[Sample, ...] = ()

    def param(self, path: str) -> Param:
        """The swept parameter `path`."""
        return next(p for p in self.params if p.path == path)


def latin_hypercube(n_samples: int, n_dims: int, seed: int) -> np.ndarray:
    """Seeded Latin hypercube in [0, 1)^d (scipy.stats.qmc): each of the n equal strata of
    every axis holds exactly one sample, at a uniform random place within it."""
    return qmc.LatinHypercube(d=n_dims, rng=np.random.default_rng(seed)).random(n_samples)


def _lhs_values(params: tuple[Param, ...], n_samples: int, seed: int) -> list[tuple[Any, ...]]:
    u = latin_hypercube(n_samples, len(params), seed)
    rows = []
    for k in range(n_samples):
        row = []
        for d, p in enumerate(params):
            low, high = p.values
            v = low + u[k, d] * (high - low)
            assert p.spec is not None
            row.append(min(max(round(v), low), high) if p.spec.kind is int else float(v))
        rows.append(tuple(row))
    return rows


def _apply(
    tables: dict[str, dict[str, Any]], items: Iterable[tuple[str, str, Any]]
) -> tuple[dict, dict, dict]:
    """The case's master, plant and agents tables with the values set, agents expanded for the
    resulting n (Gamma[i,j] sets Gamma[j,i] too, keeping Γ symmetric)."""
    items = list(items)
    master, plant = dict(tables["master"]), dict(tables["plant"])
    for group, name, value in items:
        if group == "master":
            master[name] = value
        elif group == "plant":
            plant[name] = value
    n = MasterSettings(**master).n_agents
    agents = expand_agents(tables["agents"], n, "agents")
    for group, name, value in items:
        if group != "agents":
            continue
        base, index = names.split(name)
        if len(index) == 2:
            i, j = index
            agents[names.element(base, (i, j))] = value
            agents[names.element(base, (j, i))] = value
        else:
            agents.update(expand_agents({name: value}, n, "agents"))
    return master, plant, agents


def _digest(obj: Any) -> str:
    text = json.dumps(obj, sort_keys=True, default=repr, allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()[:8]


def _sample(
    index: int,
    width: int,
    values: dict[str, Any],
    plan: Plan,
    identity: dict[str, Any],
    description: str,
) -> Sample:
    run_id = f"{index:0{width}d}-{_digest({**identity, 'values': list(values.items())})}"
    items = [*plan.override_items, *((p.group, p.name, values[p.path]) for p in plan.params)]
    text = ", ".join(f"{k} = {format_value(v)}" for k, v in values.items())
    try:
        master, plant, agents = _apply(plan.scenario.tables[plan.case_name], items)
    except ConfigError as exc:
        return Sample(index, run_id, values, None, f"[master] {exc}")
    except ScenarioError as exc:
        return Sample(index, run_id, values, None, str(exc))
    try:
        case = resolve_case(
            run_id,
            f"{description}; {text}",
            master,
            plant,
            agents,
            plan.scenario.path.parent,
            plan.limits,
        )
    except ScenarioError as exc:
        # resolve_case names the case; the run id is the manifest row's own.
        return Sample(index, run_id, values, None, str(exc).removeprefix(f"case {run_id!r}: "))
    return Sample(index, run_id, values, case, None)


def load_sweep(
    path: str | Path, overrides: dict[str, Any] | None = None, limits: Limits | None = None
) -> Sweep:
    """Read and validate a sweep file; every sample of its design is resolved.

    `overrides` ({"master.stop_time": 2.0}, …) are added to the file's [overrides] table (and
    win over it), as `dps-cosim sweep --set` does.
    """
    plan = read_plan(path, overrides, limits)
    if plan.design == "factorial":
        count = math.prod(len(p.values) for p in plan.params)
        if count > MAX_RUNS:
            raise SweepError(f"[parameters]: the design has {count} runs; at most {MAX_RUNS}")
        combos: list[tuple[Any, ...]] = list(itertools.product(*(p.values for p in plan.params)))
    else:
        assert plan.n_samples is not None and plan.seed is not None
        combos = _lhs_values(plan.params, plan.n_samples, plan.seed)
    tables = plan.scenario.tables[plan.case_name]
    identity = {"case": tables, "overrides": list(plan.override_items), "engine": plan.engine}
    description = plan.scenario.cases[plan.case_name].description
    width = max(4, len(str(len(combos) - 1)))
    samples = tuple(
        _sample(
            k,
            width,
            dict(zip((p.path for p in plan.params), combo, strict=True)),
            plan,
            identity,
            description,
        )
        for k, combo in enumerate(combos)
    )
    return Sweep(**{f.name: getattr(plan, f.name) for f in fields(plan)}, samples=samples)
