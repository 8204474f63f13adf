"""Scenario files (TOML): the plant, the agents, the master settings and named cases.

    [master]  n_agents, profile_points, start_time, stop_time, step, scheme, interpolate,
              direct_substeps
    [plant]   plant FMU parameters (fmus/plant/params.py)
    [agents]  agents FMU parameters; per-agent ones as lists (m = [1, 1]) or one number for
              all, Gamma as a nested list
    [cases.NAME]  description, and [cases.NAME.plant|agents|master] overriding the base

Everything is validated on load: unknown keys (named with their table), wrong types, and
values out of range (the configs' own bounds) are refused with a ScenarioError.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import tomllib

from fmus.agents.params import PER_AGENT, agents_config, agents_parameters
from fmus.common.errors import ConfigError
from fmus.common.params import ParamSpec, merged
from fmus.plant.params import PLANT_PARAMETERS, plant_config

SCHEMES = ("gauss-seidel", "jacobi")


class ScenarioError(ValueError):
    """A scenario file is refused; the message names the table, the key and the reason."""


@dataclass(frozen=True)
class MasterSettings:
    """Settings of the master algorithm; t = start_time + k·step, k = 0..n_steps."""

    n_agents: int = 2
    profile_points: int = 101
    start_time: float = 0.0
    stop_time: float = 20.0
    step: float = 0.01
    scheme: str = "gauss-seidel"
    interpolate: bool = True
    direct_substeps: int = 8

    def __post_init__(self) -> None:
        if not 1 <= self.n_agents <= 64:
            raise ConfigError("n_agents", f"= {self.n_agents} is out of range 1..64")
        if not 1 <= self.profile_points <= 2000:
            raise ConfigError("profile_points", f"= {self.profile_points} is out of range 1..2000")
        for key in ("start_time", "stop_time", "step"):
            if not math.isfinite(getattr(self, key)):
                raise ConfigError(key, "must be finite")
        if self.step <= 0.0:
            raise ConfigError("step", f"= {self.step:g} is invalid: the step must be > 0")
        if self.stop_time <= self.start_time:
            raise ConfigError(
                "stop_time", f"= {self.stop_time:g} must be > start_time = {self.start_time:g}"
            )
        ratio = (self.stop_time - self.start_time) / self.step
        if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio):
            raise ConfigError(
                "step",
                f"= {self.step:g} does not divide stop_time − start_time = "
                f"{self.stop_time - self.start_time:g} into whole steps",
            )
        if self.scheme not in SCHEMES:
            raise ConfigError("scheme", f"= {self.scheme!r}; valid values are {SCHEMES}")
        if not 1 <= self.direct_substeps <= 1000:
            raise ConfigError(
                "direct_substeps", f"= {self.direct_substeps} is out of range 1..1000"
            )

    @property
    def n_steps(self) -> int:
        """Number of communication steps."""
        return round((self.stop_time - self.start_time) / self.step)


_MASTER_SPECS = tuple(ParamSpec(f.name, f.default, f.name) for f in fields(MasterSettings))


@dataclass(frozen=True)
class Case:
    """One fully resolved, validated case of a scenario."""

    name: str
    description: str
    master: MasterSettings
    plant: dict[str, Any]
    agents: dict[str, Any]


@dataclass(frozen=True)
class Scenario:
    """A loaded scenario file: its cases in file order."""

    name: str
    description: str
    path: Path
    cases: dict[str, Case]
    #: Each case's tables as written (base tables with the case's overrides, not yet resolved):
    #: {"master": {...}, "plant": {...}, "agents": {...}}, for tools that change some values
    #: and resolve the case again (parameter sweeps).
    tables: dict[str, dict[str, dict[str, Any]]] = field(
        default_factory=dict, repr=False, compare=False
    )

    def case(self, name: str) -> Case:
        """The case `name`, or ScenarioError listing the cases there are."""
        if name not in self.cases:
            raise ScenarioError(
                f"{self.path.name}: no case {name!r}; cases are {', '.join(self.cases)}"
            )
        return self.cases[name]


def _check_keys(table: dict[str, Any], allowed: tuple[str, ...], where: str) -> None:
    for key in table:
        if key not in allowed:
            raise ScenarioError(
                f"unknown key {key!r} in table [{where}]; allowed keys: {', '.join(allowed)}"
            )


def _expand_agents(table: dict[str, Any], n: int, where: str) -> dict[str, Any]:
    """Lists and scalars of per-agent parameters → name[i]; Gamma's nested list → Gamma[i,j]."""
    per_agent = {spec[0] for spec in PER_AGENT}
    out: dict[str, Any] = {}
    for key, value in table.items():
        if key in per_agent:
            values = value if isinstance(value, list) else [value] * n
            if len(values) != n:
                raise ScenarioError(
                    f"[{where}] {key}: has {len(values)} entries but n_agents = {n}"
                )
            out.update({f"{key}[{i + 1}]": v for i, v in enumerate(values)})
        elif key == "Gamma":
            if not (
                isinstance(value, list)
                and len(value) == n
                and all(isinstance(r, list) and len(r) == n for r in value)
            ):
                raise ScenarioError(f"[{where}] Gamma: must be an {n}×{n} nested list")
            out.update({f"Gamma[{i + 1},{j + 1}]": value[i][j] for i in range(n) for j in range(n)})
        else:
            out[key] = value
    return out


def _agent_keys(n: int) -> tuple[str, ...]:
    names = [s.name for s in agents_parameters(n) if "[" not in s.name]
    return (
        *names,
        *(spec[0] for spec in PER_AGENT),
        "Gamma",
        *(s.name for s in agents_parameters(n) if "[" in s.name),
    )


def _resolve(
    name: str, description: str, master: dict, plant: dict, agents: dict, base_dir: Path
) -> Case:
    try:
        settings = MasterSettings(**merged(_MASTER_SPECS, master, ""))
    except ConfigError as exc:
        raise ScenarioError(f"case {name!r}: [master] {exc}") from exc
    n, k = settings.n_agents, settings.profile_points
    try:
        plant_params = merged(PLANT_PARAMETERS, plant, "")
        plant_config(plant_params, n, k, base_dir)
    except ConfigError as exc:
        raise ScenarioError(f"case {name!r}: [plant] {exc}") from exc
    try:
        agents_params = merged(agents_parameters(n), _expand_agents(agents, n, "agents"), "")
        agents_config(agents_params, n)
    except ConfigError as exc:
        raise ScenarioError(f"case {name!r}: [agents] {exc}") from exc
    return Case(name, description, settings, plant_params, agents_params)


def read_toml(path: Path, kind: str, error: type[ValueError]) -> dict[str, Any]:
    """The TOML file's tables, or `error` saying the file is missing or not TOML."""
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError as exc:
        raise error(f"{kind} file {str(path)!r} does not exist") from exc
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path.name}: not valid TOML: {exc}") from exc


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file; every case is resolved and checked."""
    path = Path(path)
    data = read_toml(path, "scenario", ScenarioError)
    _check_keys(data, ("scenario", "master", "plant", "agents", "cases"), "top level")
    head = data.get("scenario", {})
    _check_keys(head, ("name", "description"), "scenario")
    master = data.get("master", {})
    _check_keys(master, tuple(s.name for s in _MASTER_SPECS), "master")
    n_base = master.get("n_agents", MasterSettings.n_agents)
    plant = data.get("plant", {})
    _check_keys(plant, tuple(s.name for s in PLANT_PARAMETERS), "plant")
    agents = data.get("agents", {})
    for name, table in (("master", master), ("plant", plant), ("agents", agents)):
        if not isinstance(table, dict):
            raise ScenarioError(f"[{name}] must be a table")
    cases_table = data.get("cases", {"base": {}})
    if not cases_table:
        raise ScenarioError(f"{path.name}: [cases] is empty")
    cases: dict[str, Case] = {}
    tables: dict[str, dict[str, dict[str, Any]]] = {}
    for case_name, case in cases_table.items():
        where = f"cases.{case_name}"
        if not isinstance(case, dict):
            raise ScenarioError(f"[{where}] must be a table")
        _check_keys(case, ("description", "master", "plant", "agents"), where)
        c_master = {**master, **case.get("master", {})}
        _check_keys(case.get("master", {}), tuple(s.name for s in _MASTER_SPECS), f"{where}.master")
        _check_keys(
            case.get("plant", {}), tuple(s.name for s in PLANT_PARAMETERS), f"{where}.plant"
        )
        n = c_master.get("n_agents", n_base)
        if not isinstance(n, int) or isinstance(n, bool):
            raise ScenarioError(f"[{where}.master] n_agents: = {n!r} must be an integer")
        _check_keys(agents, _agent_keys(n), "agents")
        _check_keys(case.get("agents", {}), _agent_keys(n), f"{where}.agents")
        description = case.get("description", "")
        if not isinstance(description, str):
            raise ScenarioError(f"[{where}] description: must be a string")
        tables[case_name] = {
            "master": c_master,
            "plant": {**plant, **case.get("plant", {})},
            "agents": {**agents, **case.get("agents", {})},
        }
        t = tables[case_name]
        cases[case_name] = _resolve(
            case_name, description, t["master"], t["plant"], t["agents"], path.parent
        )
    return Scenario(head.get("name", path.stem), head.get("description", ""), path, cases, tables)
