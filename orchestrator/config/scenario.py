"""Scenario files (TOML): the plant, the agents, the master settings and named cases.

    [scenario]    name, description
    [master]      n_agents, profile_points, start_time, stop_time, step, scheme, interpolate,
                  direct_substeps
    [plant]       plant FMU parameters (fmus/plant/params.py)
    [agents]      agents FMU parameters; per-agent ones as lists (m = [1, 1]) or one number for
                  all, Gamma as a nested list
    [cases.NAME]  description, and [cases.NAME.plant|agents|master] overriding the base
    [report]      optional: how the report names and draws the cases (orchestrator/report)

The file is read into a pydantic model (`ScenarioFile`): unknown keys are refused with their
table, types, choices and bounds come from the FMUs' own parameter specs. Each case is then
resolved into a frozen `Case` whose two configs are built (and so checked) once.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

import tomllib
from pydantic import Field, StrictStr, ValidationError

from fmus.agents.params import AGENTS_PARAMETERS, agents_config
from fmus.common import names
from fmus.common.errors import ConfigError
from fmus.common.params import ParamSpec, spec_table
from fmus.plant.config import history_nbytes
from fmus.plant.params import PLANT_PARAMETERS, plant_config
from orchestrator.config.fields import Table, explain, table_model
from orchestrator.config.report import Report
from orchestrator.errors import UsageError
from orchestrator.files import read_input, safe_component
from orchestrator.run.coupling import SHARED_PARAMETERS

if TYPE_CHECKING:
    from fmus.agents.config import AgentsConfig
    from fmus.plant.config import PlantConfig

SCHEMES = ("gauss-seidel", "jacobi")

#: The master's settings, declared as the FMU parameters are (type, default, bounds).
MASTER_SETTINGS: tuple[ParamSpec, ...] = (
    ParamSpec("n_agents", 2, "number of agents n", meaning="the number of agents", ge=1, le=64),
    ParamSpec(
        "profile_points", 101, "profile points K", meaning="the number of profile points",
        ge=1, le=2000,
    ),
    ParamSpec("start_time", 0.0, "start time t0 [s]", "s", "the start time"),
    ParamSpec("stop_time", 20.0, "stop time [s]", "s", "the stop time"),
    ParamSpec("step", 0.01, "communication step h [s]", "s", "the step", gt=0.0),
    ParamSpec("scheme", "gauss-seidel", "coupling scheme", choices=SCHEMES),
    ParamSpec("interpolate", True, "give the FMUs input derivatives"),
    ParamSpec(
        "direct_substeps", 8, "coupling substeps per step of the direct engine",
        meaning="the number of direct substeps", ge=1, le=1000,
    ),
)  # fmt: skip

#: [master] step_control = { tol = …, atol = …, h_min = …, h_max = …, variables = [...] }:
#: the communication step chosen under error control (orchestrator/run/control.py).
STEP_CONTROL_SETTINGS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "tol", 1e-4,
        "relative tolerance of each step's error estimate (the default: the ‖w‖ accuracy the "
        "fixed-step defaults are held to, benchmarks/accuracy_study.py)",
        meaning="the step control's tolerance", gt=0.0, lt=1.0,
    ),
    ParamSpec(
        "atol", 0.0,
        "absolute tolerance, in each variable's unit (0: tol × the variable's largest "
        "magnitude so far)",
        meaning="the step control's absolute tolerance", ge=0.0,
    ),
    ParamSpec(
        "h_min", 0.0, "smallest step [s] (0: step / 64)", "s",
        meaning="the smallest step", ge=0.0,
    ),
    ParamSpec(
        "h_max", 0.0, "largest step [s] (0: (stop_time − start_time) / 10)", "s",
        meaning="the largest step", ge=0.0,
    ),
)  # fmt: skip
_STEP_CONTROL_DEFAULTS: dict[str, float] = {
    spec.name: float(spec.default)  # type: ignore[arg-type]
    for spec in STEP_CONTROL_SETTINGS
}
#: The variables the step's error is measured on by default: ‖w‖, θ and u.
STEP_CONTROL_VARIABLES = ("w_norm", "theta", "u")

#: Parameter specs by table kind, for the messages.
SPECS: dict[str, dict[str, ParamSpec]] = {
    "master": spec_table(MASTER_SETTINGS),
    "step_control": spec_table(STEP_CONTROL_SETTINGS),
    "plant": spec_table(PLANT_PARAMETERS),
    "agents": spec_table(AGENTS_PARAMETERS),
}


class ScenarioError(UsageError):
    """A scenario file is refused; the message names the table, the key and the reason."""

    label = "scenario refused"


@dataclass(frozen=True)
class StepControl:
    """The communication step under error control (`[master] step_control`).

    Each step's error is estimated on `variables` (base names of the FMUs' Real outputs; every
    element of an array counts), scaled by atol + tol·|value| (atol 0: tol × the variable's
    largest magnitude so far); steps stay within [h_min, h_max] (0: the defaults, resolved by
    `MasterSettings`)."""

    tol: float = _STEP_CONTROL_DEFAULTS["tol"]
    atol: float = _STEP_CONTROL_DEFAULTS["atol"]
    h_min: float = _STEP_CONTROL_DEFAULTS["h_min"]
    h_max: float = _STEP_CONTROL_DEFAULTS["h_max"]
    variables: tuple[str, ...] = STEP_CONTROL_VARIABLES

    def __post_init__(self) -> None:
        for spec in STEP_CONTROL_SETTINGS:
            object.__setattr__(self, spec.name, spec.check(getattr(self, spec.name)))
        variables = tuple(self.variables)
        if not variables:
            raise ConfigError("step_control.variables", "must name at least one variable")
        outputs = _system_outputs()
        unknown = [v for v in variables if v not in outputs]
        if unknown:
            raise ConfigError(
                "step_control.variables",
                f"{unknown[0]!r} is not a Real output of the FMUs; they are "
                f"{', '.join(sorted(outputs))}",
            )
        object.__setattr__(self, "variables", variables)
        if self.h_min and self.h_max and self.h_min > self.h_max:
            raise ConfigError(
                "step_control.h_min", f"= {self.h_min:g} must be <= h_max = {self.h_max:g}"
            )


def _system_outputs() -> dict[str, str]:
    """Base name → slave of every Real output of the two models."""
    from fmus.agents.model import AgentsModel
    from fmus.plant.model import PlantModel

    return {
        v.name: slave
        for slave, model in (("plant", PlantModel), ("agents", AgentsModel))
        for v in model.variables
        if v.causality == "output" and v.type == "Real"
    }


@dataclass(frozen=True)
class MasterSettings:
    """Settings of the master algorithm; t = start_time + k·step, k = 0..n_steps (the output
    points, and the steps themselves unless `step_control` picks them)."""

    n_agents: int = 2
    profile_points: int = 101
    start_time: float = 0.0
    stop_time: float = 20.0
    step: float = 0.01
    scheme: str = "gauss-seidel"
    interpolate: bool = True
    direct_substeps: int = 8
    step_control: StepControl | None = None

    def __post_init__(self) -> None:
        for spec in MASTER_SETTINGS:
            object.__setattr__(self, spec.name, spec.check(getattr(self, spec.name)))
        control = self.step_control
        if isinstance(control, Mapping):
            try:
                control = StepControl(**control)
            except TypeError as exc:  # an unknown key, from a caller that did not validate
                raise ConfigError("step_control", str(exc)) from None
        if control is not None:
            span = self.stop_time - self.start_time
            h_min = control.h_min or self.step / 64
            h_max = control.h_max or max(self.step, span / 10)
            if h_min > self.step or self.step > h_max:
                raise ConfigError(
                    "step",
                    f"= {self.step:g} (the first step and the output interval) must lie in "
                    f"step_control's [h_min, h_max] = [{h_min:g}, {h_max:g}]",
                )
            control = dataclasses.replace(control, h_min=h_min, h_max=h_max)
        object.__setattr__(self, "step_control", control)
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

    @property
    def span(self) -> float:
        """stop_time − start_time [s]."""
        return self.stop_time - self.start_time

    @property
    def n_steps(self) -> int:
        """Number of communication steps (output intervals under step control)."""
        return round((self.stop_time - self.start_time) / self.step)


@dataclass(frozen=True)
class Limits:
    """What one case may ask of the machine; past them it is refused before it starts, naming
    the limit and the command-line option that raises it."""

    #: communication steps of the run (--max-steps)
    max_steps: int = 1_000_000
    #: internal steps of either FMU over the whole run (--max-internal-steps)
    max_internal_steps: int = 100_000_000
    #: memory of the plant's delay history, in MiB (--max-memory)
    max_memory_mib: float = 2048.0
    #: folders a table may be read from besides the scenario's own (--tables)
    table_dirs: tuple[Path, ...] = ()

    def check(self, case: Case) -> None:
        """ConfigError naming the first limit `case` is past. Under step control the run is
        judged by its worst case: every step as short as h_min."""
        m = case.master
        control = m.step_control
        h = m.step if control is None else control.h_min
        n_steps = m.n_steps if control is None else math.ceil(m.span / h - 1e-9)
        what = (
            "(stop_time − start_time) / step"
            if control is None
            else ("(stop_time − start_time) / step_control.h_min, when every step is the shortest")
        )
        if n_steps > self.max_steps:
            raise ConfigError(
                "step" if control is None else "step_control.h_min",
                f"the run has up to {n_steps:.3g} communication steps ({what}), more than the "
                f"limit {self.max_steps} (--max-steps raises it)",
            )
        for slave, dt_max in (("plant", case.plant["dt_max"]), ("agents", case.agents["dt_max"])):
            per_step = math.ceil(h / dt_max - 1e-9)
            total = float(n_steps) * per_step
            if total > self.max_internal_steps:
                raise ConfigError(
                    f"{slave}.dt_max",
                    f"= {dt_max:g} makes {total:.3g} internal steps of the {slave} over the "
                    f"run ({per_step:.3g} per step of {h:g} s), more than the limit "
                    f"{self.max_internal_steps} (--max-internal-steps raises it)",
                )
        cfg = case.plant_config
        # The shortest internal step: h / ⌈h/dt_max⌉ is above dt_max·h/(h + dt_max) for every
        # h ≥ dt_max (a variable step may land anywhere in [h_min, h_max]).
        if control is None or h <= cfg.dt_max:
            dt = h / math.ceil(h / cfg.dt_max - 1e-9)
        else:
            dt = cfg.dt_max * h / (h + cfg.dt_max)
        need = history_nbytes(cfg.n_unknowns, cfg.delay.tau_max, dt)
        if need > self.max_memory_mib * 2**20:
            raise ConfigError(
                "plant",
                f"the delay history needs {_size(need)} (n_cells = {cfg.n_cells}, "
                f"τ_max = {cfg.delay.tau_max:g} s, internal step {dt:g} s), more than the limit "
                f"{self.max_memory_mib:g} MiB (--max-memory raises it)",
            )


def _size(nbytes: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if nbytes < 1024 or unit == "PiB":
            return f"{nbytes:.3g} {unit}"
        nbytes /= 1024
    return f"{nbytes:.3g} PiB"


# -- the file's model ----------------------------------------------------------------------------
_StepControlFields = table_model(
    "StepControlFields", STEP_CONTROL_SETTINGS, "[master] step_control: the step's error control."
)


class StepControlTable(_StepControlFields):  # type: ignore[valid-type,misc]
    """[master] step_control = { tol = …, atol = …, h_min = …, h_max = …, variables = […] }."""

    variables: list[StrictStr] | None = None


_MasterFields = table_model("MasterFields", MASTER_SETTINGS, "[master]: the master's settings.")


class MasterTable(_MasterFields):  # type: ignore[valid-type,misc]
    """[master]: the master's settings, and optionally the step's error control."""

    step_control: StepControlTable | None = None


PlantTable = table_model("PlantTable", PLANT_PARAMETERS, "[plant]: plant FMU parameters.")
AgentsTable = table_model("AgentsTable", AGENTS_PARAMETERS, "[agents]: agents FMU parameters.")


class ScenarioHead(Table):
    """[scenario]: the scenario's name (default: the file's stem) and description."""

    name: StrictStr | None = None
    description: StrictStr = ""


class CaseTable(Table):
    """[cases.NAME]: a description and tables overriding the base ones."""

    description: StrictStr = ""
    master: MasterTable = Field(default_factory=MasterTable)
    plant: PlantTable = Field(default_factory=PlantTable)  # type: ignore[valid-type]
    agents: AgentsTable = Field(default_factory=AgentsTable)  # type: ignore[valid-type]


class ScenarioFile(Table):
    """A whole scenario file."""

    scenario: ScenarioHead = Field(default_factory=ScenarioHead)
    master: MasterTable = Field(default_factory=MasterTable)
    plant: PlantTable = Field(default_factory=PlantTable)  # type: ignore[valid-type]
    agents: AgentsTable = Field(default_factory=AgentsTable)  # type: ignore[valid-type]
    cases: dict[str, CaseTable] = Field(default_factory=lambda: {"base": CaseTable()})
    report: Report = Field(default_factory=Report)


def _locate(loc: tuple[Any, ...]) -> tuple[str, str, tuple[Any, ...]]:
    """(table as written, table kind, rest) of an error location in a ScenarioFile."""
    table, kind, rest = _locate_table(loc)
    if kind == "master" and len(rest) > 1 and rest[0] == "step_control":
        return f"{table}.step_control", "step_control", rest[1:]
    return table, kind, rest


def _locate_table(loc: tuple[Any, ...]) -> tuple[str, str, tuple[Any, ...]]:
    if loc and loc[0] == "cases":
        if len(loc) > 3 and loc[2] in ("master", "plant", "agents"):
            return f"cases.{loc[1]}.{loc[2]}", str(loc[2]), loc[3:]
        if len(loc) > 2:
            return f"cases.{loc[1]}", "case", loc[2:]
        return "cases", "cases", loc[1:]
    if len(loc) <= 1:
        return "", "", loc
    return str(loc[0]), str(loc[0]), loc[1:]


def explicit(table: Any) -> dict[str, Any]:
    """The keys a table of the file sets (not the defaults)."""
    return table.model_dump(exclude_unset=True)


# -- cases -----------------------------------------------------------------------------------------
def expand_agents(table: Mapping[str, Any], n: int, where: str) -> dict[str, Any]:
    """Per-agent values (a list, or one value for all) → name[i]; Gamma's nested list →
    Gamma[i,j]; ScenarioError when a list does not fit n."""
    out: dict[str, Any] = {}
    specs = SPECS["agents"]
    for key, value in table.items():
        spec = specs.get(key)
        if spec is None or not spec.shape:
            out[key] = value
        elif len(spec.shape) == 1:
            values = value if isinstance(value, list) else [value] * n
            if len(values) != n:
                raise ScenarioError(
                    f"[{where}] {key}: has {len(values)} entries but n_agents = {n}"
                )
            out.update(zip(names.indexed(key, n), values, strict=True))
        else:
            if not (
                isinstance(value, list)
                and len(value) == n
                and all(isinstance(r, list) and len(r) == n for r in value)
            ):
                raise ScenarioError(f"[{where}] {key}: must be an {n}×{n} nested list")
            flat = [v for row in value for v in row]
            out.update(zip(names.elements(key, (n, n)), flat, strict=True))
    return out


def full_parameters(
    specs: tuple[ParamSpec, ...], sizes: Mapping[str, int], values: Mapping[str, Any]
) -> dict[str, Any]:
    """Every element of a parameter table by FMI name: the defaults, then `values` (already
    expanded to FMI names), each checked against its spec."""
    by_base = spec_table(specs)
    out: dict[str, Any] = {}
    for spec in specs:
        default = spec.default_array(sizes)
        elements = names.elements(spec.name, tuple(sizes[s] for s in spec.shape))
        flat = [default] if not spec.shape else [v for v in _flatten(default)]
        out.update(zip(elements, flat, strict=True))
    for key, value in values.items():
        if key not in out:
            raise ConfigError(key, "is not a known parameter")
        out[key] = by_base[names.split(key)[0]].check(value, key)
    return out


def _flatten(value: Any) -> list[Any]:
    if isinstance(value, list):
        return [v for item in value for v in _flatten(item)]
    return [value]


@dataclass(frozen=True)
class Case:
    """One fully resolved, validated case of a scenario.

    `plant` and `agents` hold every parameter of each FMU by FMI name (defaults included);
    `base_dir` is the scenario's folder, against which relative table paths resolve.
    """

    name: str
    description: str
    master: MasterSettings
    plant: dict[str, Any]
    agents: dict[str, Any]
    base_dir: Path | None = None
    #: folders tables may be read from: the scenario's own and those named with --tables
    table_roots: tuple[Path, ...] = ()

    @cached_property
    def plant_config(self) -> PlantConfig:
        """The plant's config (built once per case)."""
        m = self.master
        return plant_config(
            self.plant, m.n_agents, m.profile_points, self.base_dir, self.table_roots
        )

    @cached_property
    def agents_config(self) -> AgentsConfig:
        """The agents' config (built once per case)."""
        return agents_config(self.agents, self.master.n_agents)

    def files(self, slave: str) -> dict[str, Path]:
        """The files a slave reads from its resources folder: {name there: the source}. A
        table is named by its content (tables/<sha256>.csv), so copies never clash."""
        table = self.plant.get("history_table") if slave == "plant" else None
        if not table or self.plant["history"] != "table":
            return {}
        source = Path(table) if self.base_dir is None else self.base_dir / table
        digest = hashlib.sha256(source.read_bytes()).hexdigest()[:16]
        return {f"tables/{digest}.csv": source.resolve()}

    def parameters(self, slave: str) -> dict[str, Any]:
        """What a slave is given: its parameters, with a table named as `files` puts it in the
        slave's resources (an FMU reads tables only from inside its resources)."""
        params = dict(self.plant if slave == "plant" else self.agents)
        for name in self.files(slave):
            params["history_table"] = name
        return params


def resolve_case(
    name: str,
    description: str,
    master: Mapping[str, Any],
    plant: Mapping[str, Any],
    agents: Mapping[str, Any],
    base_dir: Path | None,
    limits: Limits | None = None,
) -> Case:
    """A Case from its tables as the file gives them (before agents expansion); both configs
    are built here, so every cross-parameter rule (2ε < l, Γ symmetric, …) is checked, and so
    are the limits of what the run may ask for."""
    try:
        settings = MasterSettings(**master)
    except ConfigError as exc:
        raise ScenarioError(f"case {name!r}: [master] {exc}") from exc
    except TypeError as exc:  # an unknown setting, from a caller that did not validate
        raise ScenarioError(f"case {name!r}: [master] {exc}") from exc
    n, k = settings.n_agents, settings.profile_points
    limits = limits or Limits()
    roots = (*([base_dir] if base_dir is not None else []), *limits.table_dirs)
    try:
        plant_params = full_parameters(PLANT_PARAMETERS, {"n": n, "K": k}, plant)
        plant_cfg = plant_config(plant_params, n, k, base_dir, roots)
    except ConfigError as exc:
        raise ScenarioError(f"case {name!r}: [plant] {exc}") from exc
    try:
        flat = expand_agents(agents, n, "agents")
        agents_params = full_parameters(AGENTS_PARAMETERS, {"n": n}, flat)
        agents_cfg = agents_config(agents_params, n)
    except ConfigError as exc:
        raise ScenarioError(f"case {name!r}: [agents] {exc}") from exc
    for key in SHARED_PARAMETERS:
        if plant_params[key] != agents_params[key]:
            raise ScenarioError(
                f"case {name!r}: plant.{key} = {plant_params[key]:g} and agents.{key} = "
                f"{agents_params[key]:g} differ: both FMUs hold {key} and it must be the same "
                "in both tables"
            )
    case = Case(name, description, settings, plant_params, agents_params, base_dir, roots)
    # The configs just built and checked are the case's own (its cached properties): tables
    # are read once.
    case.__dict__.update(plant_config=plant_cfg, agents_config=agents_cfg)
    try:
        limits.check(case)
    except ConfigError as exc:
        raise ScenarioError(f"case {name!r}: {exc}") from exc
    return case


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
    #: the file's [report] table: how the report names, compares and draws the cases
    report: Report = field(default_factory=Report, repr=False, compare=False)

    def case(self, name: str) -> Case:
        """The case `name`, or ScenarioError listing the cases there are."""
        if name not in self.cases:
            raise ScenarioError(
                f"{self.path.name}: no case {name!r}; cases are {', '.join(self.cases)}"
            )
        return self.cases[name]


def read_toml(path: Path, kind: str, error: type[UsageError]) -> dict[str, Any]:
    """The TOML file's tables, or `error` saying why not: missing, not a regular file, too
    large, not UTF-8 (with the byte offset) or not TOML (tomllib's line and column)."""
    try:
        data = read_input(path, kind)
    except UsageError as exc:
        raise error(str(exc)) from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        column = exc.start - (data.rfind(b"\n", 0, exc.start) + 1) + 1
        raise error(
            f"{path.name}: not UTF-8 text (line {line}, column {column}: byte {exc.start} is "
            "not UTF-8)"
        ) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path.name}: not valid TOML: {exc}") from None
    except RecursionError:
        raise error(f"{path.name}: not valid TOML: its tables or lists nest too deeply") from None


#: The keys each kind of table allows, for the messages.
ALLOWED: dict[str, tuple[str, ...]] = {
    "": tuple(ScenarioFile.model_fields),
    "scenario": tuple(ScenarioHead.model_fields),
    "case": tuple(CaseTable.model_fields),
    **{kind: tuple(specs) for kind, specs in SPECS.items()},
    "master": (*SPECS["master"], "step_control"),
    "step_control": (*SPECS["step_control"], "variables"),
}


def parse_scenario(data: Mapping[str, Any]) -> ScenarioFile:
    """The file's model, or ScenarioError naming the first key refused."""
    try:
        return ScenarioFile.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(explain(exc, _locate, SPECS, ALLOWED)) from None


def load_scenario(path: str | Path, limits: Limits | None = None) -> Scenario:
    """Read and validate a scenario file; every case is resolved and checked, against
    `limits` too (the defaults when None)."""
    path = Path(path)
    raw = read_toml(path, "scenario", ScenarioError)
    data = parse_scenario(raw)
    base = {t: explicit(getattr(data, t)) for t in ("master", "plant", "agents")}
    if not data.cases:
        raise ScenarioError(f"{path.name}: [cases] is empty")
    if not raw:
        raise ScenarioError(
            f"{path.name}: the file is empty: there is nothing to run (write a [cases.NAME] "
            "table, which may be empty, to run the FMUs' defaults)"
        )
    try:
        name = safe_component(data.scenario.name or path.stem, "[scenario] name")
        for case_name in data.cases:
            safe_component(case_name, f"[cases.{case_name}]: the case name")
    except UsageError as exc:
        raise ScenarioError(f"{path.name}: {exc}") from None
    cases: dict[str, Case] = {}
    tables: dict[str, dict[str, dict[str, Any]]] = {}
    for case_name, case in data.cases.items():
        t = {k: {**base[k], **explicit(getattr(case, k))} for k in base}
        tables[case_name] = t
        cases[case_name] = resolve_case(
            case_name, case.description, t["master"], t["plant"], t["agents"], path.parent, limits
        )
    return Scenario(name, data.scenario.description, path, cases, tables, data.report)
