"""Sweep files: a base case of a scenario, a design, and the parameters it varies.

Loading validates the file as scenario files are validated (an unknown key is refused with
its table, a wrong type or a malformed range with the key) and turns every sample of the
design into a validated `Case`. A sample whose values are out of the FMUs' ranges is not a
load error: it becomes a failed run with the message, since sweeps explore ranges.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fmus.agents.params import PER_AGENT, agents_parameters
from fmus.common.errors import ConfigError
from fmus.common.params import ParamSpec, merged
from fmus.plant.params import PLANT_PARAMETERS
from orchestrator.runner import ENGINES
from orchestrator.scenario import (
    _MASTER_SPECS,
    Case,
    MasterSettings,
    Scenario,
    ScenarioError,
    _check_keys,
    _expand_agents,
    _resolve,
    load_scenario,
    read_toml,
)

DESIGNS = ("factorial", "lhs")
#: Costs a sweep can rank its runs by: manifest column → label.
COSTS = {"int_w2": "∫‖w‖² dt", "int_u2": "∫|u|² dt", "w_norm_end": "‖w(T)‖"}
GROUPS = ("plant", "agents", "master")
MAX_RUNS = 100_000

SWEEP_KEYS = (
    "name",
    "description",
    "scenario",
    "case",
    "engine",
    "design",
    "samples",
    "seed",
    "cost",
    "heatmap",
)

_INDEXED = re.compile(r"^(?P<base>[A-Za-z_]\w*)\[(?P<i>\d+)\]$")
_GAMMA = re.compile(r"^Gamma\[\s*(?P<i>\d+)\s*,\s*(?P<j>\d+)\s*\]$")


class SweepError(ScenarioError):
    """A sweep file is refused; the message names the table, the key and the reason."""


@dataclass(frozen=True)
class Param:
    """One swept parameter, addressed as group.name (the path, as the manifest names it)."""

    path: str
    group: str
    name: str
    #: The FMU parameter's spec (for per-agent names meaning all agents: agent 1's); None for
    #: the whole Gamma matrix.
    spec: ParamSpec | None
    #: factorial: the values; lhs: (low, high).
    values: tuple[Any, ...]

    @property
    def numeric(self) -> bool:
        """A real or integer parameter (bool is not numeric here)."""
        return self.spec is not None and self.spec.kind in (float, int)

    @property
    def scalar(self) -> bool:
        """Every value is one number or string (so it can be an axis of the heat map)."""
        return all(not isinstance(v, list | dict) for v in self.values)


@dataclass(frozen=True)
class Sample:
    """One run of the design: its values, and the validated case or why it is invalid."""

    index: int
    run_id: str
    values: dict[str, Any]
    case: Case | None
    error: str | None


@dataclass(frozen=True)
class Sweep:
    """A loaded sweep file with every sample resolved."""

    name: str
    description: str
    path: Path
    scenario: Scenario
    case_name: str
    engine: str
    design: str
    cost: str
    heatmap: tuple[str, ...]
    overrides: dict[str, Any]
    params: tuple[Param, ...]
    samples: tuple[Sample, ...]
    n_samples: int | None = None
    seed: int | None = None

    def param(self, path: str) -> Param:
        """The swept parameter `path`."""
        return next(p for p in self.params if p.path == path)


def format_value(value: Any) -> str:
    """A parameter value as the manifest and the messages show it."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, list | dict):
        return json.dumps(value)
    return str(value)


def short_value(value: Any) -> str:
    """A parameter value for people: reals to 4 significant digits, the rest as format_value."""
    if isinstance(value, float) and not isinstance(value, bool):
        return f"{value:.4g}"
    return format_value(value)


def _flatten(table: dict[str, Any], where: str, prefix: str = "") -> dict[str, Any]:
    """{"agents": {"p": v}} and {"agents.p": v} both → {"agents.p": v}."""
    out: dict[str, Any] = {}
    for key, value in table.items():
        path = f"{prefix}.{key}" if prefix else key
        if isinstance(value, dict):
            inner = _flatten(value, where, path)
            clash = set(inner) & set(out)
        else:
            inner, clash = {path: value}, {path} & set(out)
        if clash:
            raise SweepError(f"[{where}] {sorted(clash)[0]!r}: is given twice")
        out.update(inner)
    return out


def _agent_names(n: int | None) -> tuple[set[str], set[str]]:
    """(scalar agents parameter names, per-agent base names)."""
    scalars = {s.name for s in agents_parameters(n or 1) if "[" not in s.name}
    return scalars, {spec[0] for spec in PER_AGENT}


def _parse_path(path: str, where: str, n: int | None) -> tuple[str, str, ParamSpec | None]:
    """(group, normalised name, spec) of a parameter path, or SweepError naming it.

    `n` is the number of agents the indices are checked against (None when n_agents itself is
    swept: then an index is checked per run).
    """
    group, dot, name = path.partition(".")
    if not dot or group not in GROUPS or not name:
        raise SweepError(
            f"[{where}] {path!r}: not a parameter path; parameters are addressed as "
            "plant.<name>, agents.<name> (agents.theta0[1], agents.Gamma[1,2], agents.d for "
            "all agents) or master.<name>"
        )
    if group == "plant":
        specs = {s.name: s for s in PLANT_PARAMETERS}
        if name not in specs:
            raise SweepError(
                f"[{where}] {path!r}: the plant has no parameter {name!r}; "
                f"plant parameters: {', '.join(specs)}"
            )
        return group, name, specs[name]
    if group == "master":
        specs = {s.name: s for s in _MASTER_SPECS}
        if name not in specs:
            raise SweepError(
                f"[{where}] {path!r}: the master has no setting {name!r}; "
                f"master settings: {', '.join(specs)}"
            )
        return group, name, specs[name]
    scalars, per_agent = _agent_names(n)
    specs = {s.name: s for s in agents_parameters(n or 1)}
    if name in scalars:
        return group, name, specs[name]
    if name in per_agent:
        return group, name, specs[f"{name}[1]"]
    if name == "Gamma":
        return group, name, None
    m, g = _INDEXED.match(name), _GAMMA.match(name)
    if m and m.group("base") in per_agent:
        i = int(m.group("i"))
        if i < 1 or (n is not None and i > n):
            raise SweepError(
                f"[{where}] {path!r}: there is no agent {i}; n_agents = {n}"
                if n is not None
                else f"[{where}] {path!r}: agents are numbered from 1"
            )
        return group, f"{m.group('base')}[{i}]", specs[f"{m.group('base')}[1]"]
    if g:
        i, j = int(g.group("i")), int(g.group("j"))
        if min(i, j) < 1 or (n is not None and max(i, j) > n):
            raise SweepError(
                f"[{where}] {path!r}: Gamma is {n}×{n} (n_agents = {n}); indices run 1..{n}"
                if n is not None
                else f"[{where}] {path!r}: Gamma's indices start at 1"
            )
        return group, f"Gamma[{i},{j}]", specs["Gamma[1,1]"]
    listed = ", ".join([*sorted(scalars), *(f"{b}, {b}[i]" for b in sorted(per_agent))])
    raise SweepError(
        f"[{where}] {path!r}: the agents have no parameter {name!r}; agents parameters: "
        f"{listed}, Gamma, Gamma[i,j]"
    )


def _targets(group: str, name: str, n: int) -> set[str]:
    """The FMU parameters a path sets (Gamma[i,j] also sets Gamma[j,i])."""
    if group != "agents":
        return {f"{group}:{name}"}
    _, per_agent = _agent_names(n)
    if name in per_agent:
        return {f"{name}[{i + 1}]" for i in range(n)}
    if name == "Gamma":
        return {f"Gamma[{i + 1},{j + 1}]" for i in range(n) for j in range(n)}
    g = _GAMMA.match(name)
    if g:
        return {f"Gamma[{g.group('i')},{g.group('j')}]", f"Gamma[{g.group('j')},{g.group('i')}]"}
    return {name}


def _check_value(
    group: str, name: str, spec: ParamSpec | None, value: Any, key: str, n: int | None
) -> None:
    """Type (and, for per-agent lists and Gamma, shape) of one value; SweepError if wrong."""
    try:
        if group == "agents" and (spec is None or name in _agent_names(n)[1]):
            if n is None:  # n_agents is swept: shapes are checked per run
                return
            specs = {s.name: s for s in agents_parameters(n)}
            for k, v in _expand_agents({name: value}, n, "agents").items():
                specs[k].check_type(v, key)
        elif spec is not None:
            spec.check_type(value, key)
    except ConfigError as exc:
        raise SweepError(str(exc)) from exc
    except ScenarioError as exc:
        raise SweepError(f"{key}: {exc}") from exc


def latin_hypercube(n_samples: int, n_dims: int, seed: int) -> np.ndarray:
    """Seeded Latin hypercube in [0, 1)^d: each of the n equal strata of every axis holds
    exactly one sample, at a uniform random place within it."""
    rng = np.random.default_rng(seed)
    u = np.empty((n_samples, n_dims))
    for d in range(n_dims):
        u[:, d] = (rng.permutation(n_samples) + rng.random(n_samples)) / n_samples
    return u


def _lhs_values(params: tuple[Param, ...], n_samples: int, seed: int) -> list[tuple[Any, ...]]:
    u = latin_hypercube(n_samples, len(params), seed)
    rows = []
    for k in range(n_samples):
        row = []
        for d, p in enumerate(params):
            low, high = p.values
            v = low + u[k, d] * (high - low)
            row.append(min(max(round(v), low), high) if p.spec.kind is int else float(v))
        rows.append(tuple(row))
    return rows


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _check_overlaps(entries: Iterable[tuple[str, str, str]], n: int | None, where: str) -> None:
    """No two paths of one table set the same FMU parameter (e.g. agents.d and agents.d[1])."""
    if n is None:
        return
    seen: dict[str, str] = {}
    for path, group, name in entries:
        for t in _targets(group, name, n):
            if t in seen:
                raise SweepError(
                    f"[{where}] {path!r}: sets {t.split(':')[-1]} as {seen[t]!r} does; "
                    "give each parameter once (Gamma[i,j] also sets Gamma[j,i])"
                )
            seen[t] = path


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
    n = MasterSettings(**merged(_MASTER_SPECS, master, "")).n_agents
    agents = _expand_agents(tables["agents"], n, "agents")
    for group, name, value in items:
        if group != "agents":
            continue
        g = _GAMMA.match(name)
        if g:
            agents[f"Gamma[{g.group('i')},{g.group('j')}]"] = value
            agents[f"Gamma[{g.group('j')},{g.group('i')}]"] = value
        else:
            agents.update(_expand_agents({name: value}, n, "agents"))
    return master, plant, agents


def _digest(obj: Any) -> str:
    text = json.dumps(obj, sort_keys=True, default=repr, allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()[:8]


def _sample(
    index: int,
    width: int,
    values: dict[str, Any],
    over_items: list[tuple[str, str, Any]],
    params: tuple[Param, ...],
    tables: dict[str, dict[str, Any]],
    identity: dict[str, Any],
    description: str,
    base_dir: Path,
) -> Sample:
    run_id = f"{index:0{width}d}-{_digest({**identity, 'values': list(values.items())})}"
    items = [*over_items, *((p.group, p.name, values[p.path]) for p in params)]
    text = ", ".join(f"{k} = {format_value(v)}" for k, v in values.items())
    try:
        master, plant, agents = _apply(tables, items)
    except ConfigError as exc:
        return Sample(index, run_id, values, None, f"[master] {exc}")
    except ScenarioError as exc:
        return Sample(index, run_id, values, None, str(exc))
    try:
        case = _resolve(run_id, f"{description}; {text}", master, plant, agents, base_dir)
    except ScenarioError as exc:
        # _resolve names the case; the run id is the manifest row's own.
        return Sample(index, run_id, values, None, str(exc).removeprefix(f"case {run_id!r}: "))
    return Sample(index, run_id, values, case, None)


def _int_key(table: dict, key: str, where: str, low: int, high: int) -> int:
    v = table[key]
    if not isinstance(v, int) or isinstance(v, bool) or not low <= v <= high:
        raise SweepError(f"[{where}] {key}: = {v!r} must be an integer in {low}..{high}")
    return v


def _str_key(table: dict, key: str, where: str, choices: Iterable[str] | None = None) -> str:
    v = table[key]
    if not isinstance(v, str):
        raise SweepError(f"[{where}] {key}: = {v!r} must be a string")
    if choices is not None and v not in tuple(choices):
        raise SweepError(
            f"[{where}] {key}: = {v!r}; valid values are {', '.join(map(repr, choices))}"
        )
    return v


def load_sweep(path: str | Path, overrides: dict[str, Any] | None = None) -> Sweep:
    """Read and validate a sweep file; every sample of its design is resolved.

    `overrides` ({"master.stop_time": 2.0}, …) are added to the file's [overrides] table (and
    win over it), as `dps-cosim sweep --set` does.
    """
    path = Path(path)
    data = read_toml(path, "sweep", SweepError)
    try:
        _check_keys(data, ("sweep", "overrides", "parameters"), "top level")
        head = data.get("sweep")
        if not isinstance(head, dict):
            raise SweepError(f"{path.name}: a [sweep] table naming the scenario is required")
        _check_keys(head, SWEEP_KEYS, "sweep")
    except SweepError:
        raise
    except ScenarioError as exc:
        raise SweepError(str(exc)) from None
    for key in ("overrides", "parameters"):
        if not isinstance(data.get(key, {}), dict):
            raise SweepError(f"[{key}] must be a table")

    for key in ("name", "description"):
        if key in head:
            _str_key(head, key, "sweep")
    if "scenario" not in head:
        raise SweepError("[sweep] scenario: is required (the scenario file, relative to this one)")
    scenario_path = path.parent / _str_key(head, "scenario", "sweep")
    try:
        scenario = load_scenario(scenario_path)
    except ScenarioError as exc:
        raise SweepError(f"[sweep] scenario = {head['scenario']!r}: {exc}") from exc
    if "case" in head:
        case_name = _str_key(head, "case", "sweep")
        if case_name not in scenario.cases:
            raise SweepError(
                f"[sweep] case: = {case_name!r} is not a case of {scenario_path.name}; "
                f"cases are {', '.join(scenario.cases)}"
            )
    elif len(scenario.cases) == 1:
        case_name = next(iter(scenario.cases))
    else:
        raise SweepError(
            f"[sweep] case: is required: {scenario_path.name} has the cases "
            f"{', '.join(scenario.cases)}"
        )
    engine = _str_key(head, "engine", "sweep", ENGINES) if "engine" in head else "fmi"
    design = _str_key(head, "design", "sweep", DESIGNS) if "design" in head else "factorial"
    cost = _str_key(head, "cost", "sweep", COSTS) if "cost" in head else "int_w2"
    n_samples = seed = None
    if design == "lhs":
        if "samples" not in head:
            raise SweepError("[sweep] samples: is required for design = 'lhs'")
        n_samples = _int_key(head, "samples", "sweep", 1, MAX_RUNS)
        seed = _int_key(head, "seed", "sweep", 0, 2**63 - 1) if "seed" in head else 0
    else:
        for key in ("samples", "seed"):
            if key in head:
                raise SweepError(f"[sweep] {key}: is only for design = 'lhs'")

    # Values set for every run: the file's [overrides], then the caller's (which win).
    file_overrides = _flatten(data.get("overrides", {}), "overrides")
    extra = dict(overrides or {})
    tables = scenario.tables[case_name]
    m_over = {
        p.partition(".")[2]: v
        for p, v in {**file_overrides, **extra}.items()
        if p.startswith("master.")
    }
    n_over = {**tables["master"], **m_over}.get("n_agents", MasterSettings.n_agents)
    if not isinstance(n_over, int) or isinstance(n_over, bool):
        raise SweepError(f"[overrides] 'master.n_agents': = {n_over!r} must be an integer")
    over: dict[str, tuple[str, str, Any]] = {}
    source: dict[str, str] = {}
    for where, table in (("overrides", file_overrides), ("--set", extra)):
        entries: dict[str, tuple[str, str, Any]] = {}
        for key, value in table.items():
            group, name, spec = _parse_path(key, where, n_over)
            _check_value(group, name, spec, value, f"[{where}] {key!r}", n_over)
            entries[f"{group}.{name}"] = (group, name, value)
        _check_overlaps(((p, g, nm) for p, (g, nm, _) in entries.items()), n_over, where)
        for path_, entry in entries.items():
            # Applied in order: a --set value wins over the file's where both set a parameter
            # (agents.theta0[1] over agents.theta0 changes agent 1 only).
            over.pop(path_, None)
            over[path_], source[path_] = entry, where
    override_values = {p: v for p, (_, _, v) in over.items()}
    raw_params = _flatten(data.get("parameters", {}), "parameters")
    if not raw_params:
        raise SweepError("[parameters]: is empty; name at least one parameter to sweep")
    n_swept = "master.n_agents" in raw_params
    n = None if n_swept else n_over

    params: list[Param] = []
    for key, value in raw_params.items():
        group, name, spec = _parse_path(key, "parameters", n)
        canonical = f"{group}.{name}"
        where = f"[parameters] {key!r}"
        if any(p.path == canonical for p in params):
            raise SweepError(f"{where}: is given twice")
        if design == "factorial":
            if not isinstance(value, list) or not value:
                raise SweepError(f"{where}: must be a non-empty list of values (design factorial)")
            shown = [format_value(v) for v in value]
            if len(set(shown)) != len(shown):
                raise SweepError(f"{where}: lists a value twice")
            for v in value:
                _check_value(group, name, spec, v, where, n)
            params.append(Param(canonical, group, name, spec, tuple(value)))
        else:
            if spec is None or spec.kind not in (float, int):
                kind = "a matrix" if spec is None else f"a {spec.kind.__name__} parameter"
                raise SweepError(
                    f"{where}: is {kind}; design lhs samples numeric parameters only, "
                    "so sweep it with design = 'factorial'"
                )
            if not (
                isinstance(value, list)
                and len(value) == 2
                and all(_number(v) and math.isfinite(v) for v in value)
            ):
                raise SweepError(
                    f"{where}: = {value!r} must be a range [low, high] of two finite numbers"
                )
            low, high = value
            if not low < high:
                raise SweepError(f"{where}: = {value!r}: low must be < high")
            if spec.kind is int and not (float(low).is_integer() and float(high).is_integer()):
                raise SweepError(f"{where}: is an integer parameter; its range must be integers")
            params.append(Param(canonical, group, name, spec, (low, high)))
    _check_overlaps(((p.path, p.group, p.name) for p in params), n, "parameters")
    params_t = tuple(params)
    if n is not None:  # an override that every sample replaces would be silently ignored
        swept = set().union(*(_targets(p.group, p.name, n) for p in params_t))
        for path_, (g, nm, _) in over.items():
            if _targets(g, nm, n) <= swept:
                raise SweepError(
                    f"[{source[path_]}] {path_!r}: is swept in [parameters], which would "
                    "override it in every run"
                )

    heatmap: tuple[str, ...] = ()
    if "heatmap" in head:
        axes = head["heatmap"]
        if not (
            isinstance(axes, list) and 1 <= len(axes) <= 2 and all(isinstance(a, str) for a in axes)
        ):
            raise SweepError("[sweep] heatmap: must list one or two swept parameters")
        resolved = []
        for a in axes:
            group, name, _ = _parse_path(a, "sweep", n)
            canonical = f"{group}.{name}"
            match = [p for p in params_t if p.path == canonical]
            if not match:
                raise SweepError(
                    f"[sweep] heatmap: {a!r} is not a swept parameter; swept: "
                    f"{', '.join(p.path for p in params_t)}"
                )
            if not match[0].scalar:
                raise SweepError(f"[sweep] heatmap: {a!r} has list values; it cannot be an axis")
            resolved.append(canonical)
        if len(set(resolved)) != len(resolved):
            raise SweepError("[sweep] heatmap: names the same parameter twice")
        heatmap = tuple(resolved)

    if design == "factorial":
        count = math.prod(len(p.values) for p in params_t)
        if count > MAX_RUNS:
            raise SweepError(f"[parameters]: the design has {count} runs; at most {MAX_RUNS}")
        combos: list[tuple[Any, ...]] = list(itertools.product(*(p.values for p in params_t)))
    else:
        combos = _lhs_values(params_t, n_samples, seed)

    over_items = list(over.values())
    identity = {"case": tables, "overrides": over_items, "engine": engine}
    description = scenario.cases[case_name].description
    width = max(4, len(str(len(combos) - 1)))
    samples = tuple(
        _sample(
            k,
            width,
            dict(zip((p.path for p in params_t), combo, strict=True)),
            over_items,
            params_t,
            tables,
            identity,
            description,
            scenario.path.parent,
        )
        for k, combo in enumerate(combos)
    )
    return Sweep(
        name=head.get("name", path.stem),
        description=head.get("description", ""),
        path=path,
        scenario=scenario,
        case_name=case_name,
        engine=engine,
        design=design,
        cost=cost,
        heatmap=heatmap,
        overrides=override_values,
        params=params_t,
        samples=samples,
        n_samples=n_samples,
        seed=seed,
    )
