"""Sweep files (TOML): a base case of a scenario, a design, and the parameters it varies.

    [sweep]        scenario (relative to this file), case, engine, design, samples, seed,
                   cost, heatmap, name, description
    [overrides]    PATH = value, set for every run
    [parameters]   PATH = [values…] (factorial) or [low, high] (lhs)

The [sweep] table is a pydantic model; parameter paths (`plant.<name>`, `agents.<name>`,
`agents.theta0[1]`, `agents.Gamma[1,2]`, `master.<name>`) are resolved against the FMUs' own
parameter specs, and values are checked for their type (not their range: a sample out of the
FMUs' ranges is a failed run with its message, since sweeps explore ranges). `read_plan`
returns the validated `Plan`; orchestrator/sweep/design.py turns it into samples.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal

from pydantic import Field, StrictInt, StrictStr, ValidationError

from fmus.common import names
from fmus.common.errors import ConfigError
from fmus.common.params import ParamSpec
from orchestrator.config.fields import Table, explain
from orchestrator.config.scenario import (
    SPECS,
    Limits,
    MasterSettings,
    Scenario,
    ScenarioError,
    expand_agents,
    load_scenario,
    read_toml,
)
from orchestrator.errors import UsageError
from orchestrator.files import safe_component

if TYPE_CHECKING:
    from collections.abc import Iterable, Mapping

DESIGNS = ("factorial", "lhs")
#: Costs a sweep can rank its runs by: manifest column → label.
COSTS = {"int_w2": "∫‖w‖² dt", "int_u2": "∫|u|² dt", "w_norm_end": "‖w(T)‖"}
GROUPS = ("plant", "agents", "master")
MAX_RUNS = 100_000


class SweepError(ScenarioError):
    """A sweep file is refused; the message names the table, the key and the reason."""

    label = "sweep refused"


_HEAD_SPECS = {
    "samples": ParamSpec("samples", 1, "", meaning="the number of samples", ge=1, le=MAX_RUNS),
    "seed": ParamSpec("seed", 0, "", meaning="the seed", ge=0, le=2**63 - 1),
    "engine": ParamSpec("engine", "fmi", "", choices=("fmi", "direct")),
    "design": ParamSpec("design", "factorial", "", choices=DESIGNS),
    "cost": ParamSpec("cost", "int_w2", "", choices=tuple(COSTS)),
}


class SweepHead(Table):
    """[sweep]: what the study runs."""

    name: StrictStr | None = None
    description: StrictStr = ""
    scenario: StrictStr | None = None
    case: StrictStr | None = None
    engine: Literal["fmi", "direct"] = "fmi"
    design: Literal["factorial", "lhs"] = "factorial"
    samples: Annotated[StrictInt, Field(ge=1, le=MAX_RUNS)] | None = None
    seed: Annotated[StrictInt, Field(ge=0, le=2**63 - 1)] | None = None
    cost: Literal["int_w2", "int_u2", "w_norm_end"] = "int_w2"
    heatmap: Annotated[list[StrictStr], Field(min_length=1, max_length=2)] | None = None


class SweepFile(Table):
    """A whole sweep file."""

    sweep: SweepHead
    overrides: dict[str, Any] = Field(default_factory=dict)
    parameters: dict[str, Any] = Field(default_factory=dict)


def _locate(loc: tuple[Any, ...]) -> tuple[str, str, tuple[Any, ...]]:
    if len(loc) <= 1:
        return "", "", loc
    return str(loc[0]), str(loc[0]), loc[1:]


_ALLOWED = {"": tuple(SweepFile.model_fields), "sweep": tuple(SweepHead.model_fields)}


@dataclass(frozen=True)
class Param:
    """One swept parameter, addressed as group.name (the path, as the manifest names it)."""

    path: str
    group: str
    name: str
    #: The FMU parameter's spec (for per-agent names meaning all agents, and for Gamma[i,j],
    #: the array's spec); None for the whole Gamma matrix.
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
class Plan:
    """A validated sweep file: what the designs need."""

    name: str
    description: str
    path: Path
    scenario: Scenario
    case_name: str
    engine: str
    design: str
    cost: str
    heatmap: tuple[str, ...]
    #: FMU-parameter path → value, set for every run (the file's, then the caller's)
    overrides: dict[str, Any]
    #: the overrides as (group, name, value), in the order they apply
    override_items: tuple[tuple[str, str, Any], ...]
    params: tuple[Param, ...]
    #: what one run may ask of the machine (a sample past it is a failed run)
    limits: Limits
    n_samples: int | None
    seed: int | None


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


def flatten(table: Mapping[str, Any], where: str, prefix: str = "") -> dict[str, Any]:
    """{"agents": {"p": v}} and {"agents.p": v} both → {"agents.p": v}."""
    out: dict[str, Any] = {}
    for key, value in table.items():
        path = f"{prefix}.{key}" if prefix else key
        if isinstance(value, dict):
            inner = flatten(value, where, path)
            clash = set(inner) & set(out)
        else:
            inner, clash = {path: value}, {path} & set(out)
        if clash:
            raise SweepError(f"[{where}] {sorted(clash)[0]!r}: is given twice")
        out.update(inner)
    return out


def _agent_names() -> tuple[set[str], set[str], set[str]]:
    """(scalar, per-agent and matrix agents parameter names)."""
    specs = SPECS["agents"].values()
    return (
        {s.name for s in specs if not s.shape},
        {s.name for s in specs if len(s.shape) == 1},
        {s.name for s in specs if len(s.shape) == 2},
    )


def parse_path(path: str, where: str, n: int | None) -> tuple[str, str, ParamSpec | None]:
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
    if group in ("plant", "master"):
        specs = SPECS[group]
        if name not in specs:
            what = "parameter" if group == "plant" else "setting"
            raise SweepError(
                f"[{where}] {path!r}: the {group} has no {what} {name!r}; "
                f"{group} {what}s: {', '.join(specs)}"
            )
        return group, name, specs[name]
    scalars, per_agent, matrices = _agent_names()
    specs = SPECS["agents"]
    if name in scalars or name in per_agent:
        return group, name, specs[name]
    if name in matrices:
        return group, name, None
    try:
        base, index = names.split(name)
    except names.BadNameError:
        base, index = name, ()
    if base in per_agent and len(index) == 1:
        (i,) = index
        if n is not None and i > n:
            raise SweepError(f"[{where}] {path!r}: there is no agent {i}; n_agents = {n}")
        return group, names.element(base, index), specs[base]
    if base in matrices and len(index) == 2:
        if n is not None and max(index) > n:
            raise SweepError(
                f"[{where}] {path!r}: {base} is {n}×{n} (n_agents = {n}); indices run 1..{n}"
            )
        return group, names.element(base, index), specs[base]
    listed = ", ".join([*sorted(scalars), *(f"{b}, {b}[i]" for b in sorted(per_agent))])
    mats = ", ".join(f"{b}, {b}[i,j]" for b in sorted(matrices))
    raise SweepError(
        f"[{where}] {path!r}: the agents have no parameter {name!r}; agents parameters: "
        f"{listed}, {mats}"
    )


def targets(group: str, name: str, n: int) -> set[str]:
    """The FMU parameters a path sets (Gamma[i,j] also sets Gamma[j,i])."""
    if group != "agents":
        return {f"{group}:{name}"}
    _, per_agent, matrices = _agent_names()
    if name in per_agent:
        return set(names.indexed(name, n))
    if name in matrices:
        return set(names.elements(name, (n, n)))
    base, index = names.split(name)
    if base in matrices:
        i, j = index
        return {names.element(base, (i, j)), names.element(base, (j, i))}
    return {name}


def check_value(
    group: str, name: str, spec: ParamSpec | None, value: Any, key: str, n: int | None
) -> None:
    """Type (and, for per-agent lists and matrices, shape) of one value; SweepError if wrong."""
    _, per_agent, matrices = _agent_names()
    try:
        if group == "agents" and (name in per_agent or name in matrices):
            if n is None:  # n_agents is swept: shapes are checked per run
                return
            for k, v in expand_agents({name: value}, n, "agents").items():
                SPECS["agents"][names.split(k)[0]].check_type(v, key)
        elif spec is not None:
            spec.check_type(value, key)
    except ConfigError as exc:
        raise SweepError(str(exc)) from exc
    except ScenarioError as exc:
        raise SweepError(f"{key}: {exc}") from exc


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def check_overlaps(entries: Iterable[tuple[str, str, str]], n: int | None, where: str) -> None:
    """No two paths of one table set the same FMU parameter (e.g. agents.d and agents.d[1])."""
    if n is None:
        return
    seen: dict[str, str] = {}
    for path, group, name in entries:
        for t in targets(group, name, n):
            if t in seen:
                raise SweepError(
                    f"[{where}] {path!r}: sets {t.split(':')[-1]} as {seen[t]!r} does; "
                    "give each parameter once (Gamma[i,j] also sets Gamma[j,i])"
                )
            seen[t] = path


def _head(data: Mapping[str, Any], path: Path) -> SweepHead:
    if not isinstance(data.get("sweep"), dict):
        raise SweepError(f"{path.name}: a [sweep] table naming the scenario is required")
    try:
        return SweepFile.model_validate(data).sweep
    except ValidationError as exc:
        raise SweepError(explain(exc, _locate, {"sweep": _HEAD_SPECS}, _ALLOWED)) from None


def read_plan(
    path: str | Path, overrides: Mapping[str, Any] | None = None, limits: Limits | None = None
) -> Plan:
    """Read and validate a sweep file.

    `overrides` ({"master.stop_time": 2.0}, …) are added to the file's [overrides] table (and
    win over it), as `dps-cosim sweep --set` does.
    """
    path = Path(path)
    data = read_toml(path, "sweep", SweepError)
    head = _head(data, path)
    if head.scenario is None:
        raise SweepError("[sweep] scenario: is required (the scenario file, relative to this one)")
    scenario_path = path.parent / head.scenario
    try:
        scenario = load_scenario(scenario_path, limits)
    except ScenarioError as exc:
        raise SweepError(f"[sweep] scenario = {head.scenario!r}: {exc}") from exc
    if head.case is not None:
        case_name = head.case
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
    n_samples = seed = None
    if head.design == "lhs":
        if head.samples is None:
            raise SweepError("[sweep] samples: is required for design = 'lhs'")
        n_samples, seed = head.samples, head.seed or 0
    else:
        for key in ("samples", "seed"):
            if getattr(head, key) is not None:
                raise SweepError(f"[sweep] {key}: is only for design = 'lhs'")

    # Values set for every run: the file's [overrides], then the caller's (which win).
    file_overrides = flatten(data.get("overrides", {}), "overrides")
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
            group, name, spec = parse_path(key, where, n_over)
            check_value(group, name, spec, value, f"[{where}] {key!r}", n_over)
            entries[f"{group}.{name}"] = (group, name, value)
        check_overlaps(((p, g, nm) for p, (g, nm, _) in entries.items()), n_over, where)
        for path_, entry in entries.items():
            # Applied in order: a --set value wins over the file's where both set a parameter
            # (agents.theta0[1] over agents.theta0 changes agent 1 only).
            over.pop(path_, None)
            over[path_], source[path_] = entry, where
    raw_params = flatten(data.get("parameters", {}), "parameters")
    if not raw_params:
        raise SweepError("[parameters]: is empty; name at least one parameter to sweep")
    n = None if "master.n_agents" in raw_params else n_over
    params = tuple(_param(key, value, head.design, n) for key, value in raw_params.items())
    seen: set[str] = set()
    for p in params:
        if p.path in seen:
            raise SweepError(f"[parameters] {p.path!r}: is given twice")
        seen.add(p.path)
    check_overlaps(((p.path, p.group, p.name) for p in params), n, "parameters")
    if n is not None:  # an override that every sample replaces would be silently ignored
        swept = set().union(*(targets(p.group, p.name, n) for p in params))
        for path_, (g, nm, _) in over.items():
            if targets(g, nm, n) <= swept:
                raise SweepError(
                    f"[{source[path_]}] {path_!r}: is swept in [parameters], which would "
                    "override it in every run"
                )
    try:
        name = safe_component(head.name or path.stem, "[sweep] name")
    except UsageError as exc:
        raise SweepError(f"{path.name}: {exc}") from None
    return Plan(
        name=name,
        description=head.description,
        path=path,
        scenario=scenario,
        case_name=case_name,
        engine=head.engine,
        design=head.design,
        cost=head.cost,
        heatmap=_heatmap(head.heatmap, params, n),
        overrides={p: v for p, (_, _, v) in over.items()},
        override_items=tuple(over.values()),
        params=params,
        limits=limits or Limits(),
        n_samples=n_samples,
        seed=seed,
    )


def _param(key: str, value: Any, design: str, n: int | None) -> Param:
    group, name, spec = parse_path(key, "parameters", n)
    canonical = f"{group}.{name}"
    where = f"[parameters] {key!r}"
    if design == "factorial":
        if not isinstance(value, list) or not value:
            raise SweepError(f"{where}: must be a non-empty list of values (design factorial)")
        shown = [format_value(v) for v in value]
        if len(set(shown)) != len(shown):
            raise SweepError(f"{where}: lists a value twice")
        for v in value:
            check_value(group, name, spec, v, where, n)
        return Param(canonical, group, name, spec, tuple(value))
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
        raise SweepError(f"{where}: = {value!r} must be a range [low, high] of two finite numbers")
    low, high = value
    if not low < high:
        raise SweepError(f"{where}: = {value!r}: low must be < high")
    if spec.kind is int and not (float(low).is_integer() and float(high).is_integer()):
        raise SweepError(f"{where}: is an integer parameter; its range must be integers")
    return Param(canonical, group, name, spec, (low, high))


def _heatmap(axes: list[str] | None, params: tuple[Param, ...], n: int | None) -> tuple[str, ...]:
    if axes is None:
        return ()
    resolved = []
    for a in axes:
        group, name, _ = parse_path(a, "sweep", n)
        canonical = f"{group}.{name}"
        match = [p for p in params if p.path == canonical]
        if not match:
            raise SweepError(
                f"[sweep] heatmap: {a!r} is not a swept parameter; swept: "
                f"{', '.join(p.path for p in params)}"
            )
        if not match[0].scalar:
            raise SweepError(f"[sweep] heatmap: {a!r} has list values; it cannot be an axis")
        resolved.append(canonical)
    if len(set(resolved)) != len(resolved):
        raise SweepError("[sweep] heatmap: names the same parameter twice")
    return tuple(resolved)
