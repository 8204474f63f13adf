"""Run the cases of a scenario through the FMI master or the direct engine, and write results."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from orchestrator.errors import CoSimError
from orchestrator.files import remove_stale
from orchestrator.fmu.extract import extracted, fresh_folder, place_files
from orchestrator.fmu.slave import FmuSlave, LogRecord, LogSink
from orchestrator.run.control import TICKS, StepController, StepStats, error_variables, resample
from orchestrator.run.coupling import (
    MODEL_CLASSES,
    SHARED_PARAMETERS,
    Coupling,
    layouts_for,
    recorded_variables,
)
from orchestrator.run.direct import direct_slave
from orchestrator.run.master import (
    ALGORITHMS,
    Algorithm,
    Execution,
    Manipulator,
    Observer,
    Slave,
)
from orchestrator.run.observers import ProgressBar, Recorder, write_results_csv

if TYPE_CHECKING:
    from collections.abc import Callable

    from orchestrator.config.scenario import Case, MasterSettings, Scenario


class Engine(StrEnum):
    """What steps the models: their FMUs through fmpy, or the models in-process."""

    fmi = "fmi"
    direct = "direct"


ENGINES = tuple(e.value for e in Engine)


@dataclass
class CaseRun:
    """What one case produced: its records (complete or up to a failure) and how it ended."""

    case: Case
    engine: str
    result: np.ndarray
    wall_seconds: float
    error: str | None = None
    #: Seconds inside the slaves' calls: FMI calls, or the models' for the direct engine.
    slave_call_seconds: float = 0.0
    log: list[LogRecord] = field(default_factory=list)
    #: accepted and rejected steps, the smallest and largest h (fixed steps: none rejected)
    steps: StepStats = field(default_factory=lambda: StepStats())

    @property
    def ok(self) -> bool:
        """True when every step ran."""
        return self.error is None


def _check_sizes(case: Case, slaves: dict[str, Slave], k_fmu: int) -> None:
    """n agrees between the FMUs and the scenario, and so does K; raise CoSimError otherwise."""
    n, k = case.master.n_agents, case.master.profile_points
    for name, slave in slaves.items():
        if slave.n_agents != n:
            raise CoSimError(
                "master",
                "check",
                3,
                [
                    f"the {name} FMU has n = {slave.n_agents} agents but the scenario's "
                    f"n_agents = {n}; rebuild with `dps-cosim build --agents {n}`"
                ],
            )
    if k_fmu != k:
        raise CoSimError(
            "master",
            "check",
            3,
            [
                f"the plant FMU has K = {k_fmu} profile points but the scenario's "
                f"profile_points = {k}; rebuild with `dps-cosim build --profile-points {k}`"
            ],
        )


def _check_shared(slaves: dict[str, Slave]) -> None:
    """The parameters both FMUs hold agree (read back from the FMUs after setting them)."""
    for name in SHARED_PARAMETERS:
        p = float(slaves["plant"].get((name,))[0])
        a = float(slaves["agents"].get((name,))[0])
        if p != a:
            raise CoSimError(
                "master",
                "check",
                3,
                [
                    f"the plant's {name} = {p:g} and the agents' {name} = {a:g} differ: both "
                    "FMUs hold it and it must be the same (the box, the walls)"
                ],
            )


def make_algorithm(scheme: str, interpolate: bool) -> Algorithm:
    """The master algorithm by name, with or without input derivatives."""
    if scheme not in ALGORITHMS:
        raise ValueError(f"unknown scheme {scheme!r}; schemes are {', '.join(ALGORITHMS)}")
    return ALGORITHMS[scheme](interpolate)


def make_slaves(
    case: Case,
    engine: str,
    fmus: dict[str, Path] | None,
    sink: LogSink | None,
    unzip_dirs: dict[str, Path] | None = None,
) -> dict[str, Slave]:
    """The slaves of a case for the chosen engine, in the coupling's order.

    `unzip_dirs` ({"plant": dir, "agents": dir}) names the extractions of the FMUs to use;
    by default each FMU is extracted once per process (`extracted`) and reused by every case.
    """
    n, k = case.master.n_agents, case.master.profile_points
    if engine == Engine.fmi:
        if fmus is None:
            raise ValueError("the fmi engine needs the FMU paths")
        slaves: dict[str, Slave] = {}
        try:
            dirs = unzip_dirs or {m: extracted(fmus[m])[0] for m in MODEL_CLASSES}
            for model in MODEL_CLASSES:
                slaves[model] = FmuSlave(
                    fmus[model], model, sink, unzip_dir=dirs[model], files=case.files(model)
                )
            plant = slaves["plant"]
            assert isinstance(plant, FmuSlave)
            _check_sizes(case, slaves, len(plant.names("w_profile")))
        except BaseException:
            for s in slaves.values():
                s.finish()
            raise
        return slaves
    if engine == Engine.direct:
        slaves = {}
        for name in MODEL_CLASSES:
            files = case.files(name)
            resources = fresh_folder(f"direct_{name}") if files else None
            if resources is not None:
                place_files(resources, files)
            slaves[name] = direct_slave(name, n, k, sink=sink, resources=resources)
        return slaves
    raise ValueError(f"unknown engine {engine!r}; engines are {', '.join(ENGINES)}")


def run_case(
    case: Case,
    engine: str = "fmi",
    fmus: dict[str, Path] | None = None,
    *,
    sink: LogSink | None = None,
    manipulators: list[Manipulator] | None = None,
    progress: bool = False,
    direct_substeps: int | None = None,
    scheme: str | None = None,
    unzip_dirs: dict[str, Path] | None = None,
) -> CaseRun:
    """Run one case; a failure ends it early with what was recorded kept in the result."""
    m = case.master
    log: list[LogRecord] = []

    def collect(record: LogRecord) -> None:
        log.append(record)
        if sink is not None:
            sink(record)

    layouts = layouts_for(m.n_agents, m.profile_points)
    control = None
    if m.step_control is not None:
        control = StepController(m.step_control, error_variables(m.step_control, layouts))
    substeps = (
        1 if engine == Engine.fmi or control is not None else (direct_substeps or m.direct_substeps)
    )
    recorder = Recorder(recorded_variables(layouts), every=substeps)
    t0 = time.perf_counter()
    try:
        slaves = make_slaves(case, engine, fmus, collect, unzip_dirs)
    except CoSimError as exc:
        return CaseRun(case, engine, recorder.result(), time.perf_counter() - t0, str(exc), log=log)
    error: CoSimError | None = None
    execution: Execution | None = None
    try:
        for slave in slaves.values():
            slave.setup(m.start_time)
        for name, slave in slaves.items():
            slave.set_parameters(case.parameters(name))
        _check_shared(slaves)
        observers: list[Observer] = [
            recorder,
            ProgressBar(f"{case.name} ({engine})", enabled=progress),
        ]
        execution = Execution(
            slaves=slaves,
            coupling=Coupling.of(layouts),
            start_time=m.start_time,
            step_size=m.step / substeps,
            n_steps=m.n_steps * substeps,
            algorithm=make_algorithm(scheme or m.scheme, m.interpolate),
            observers=observers,
            manipulators=list(manipulators or []),
            control=control,
            watched=recorder.variables,
        )
        error = execution.run()
    except CoSimError as exc:
        error = exc
    finally:
        for slave in slaves.values():
            try:
                slave.finish()
            except CoSimError as exc:
                error = error or exc
    calls = sum(s.call_seconds for s in slaves.values())
    result = recorder.result()
    if control is not None:
        result = on_output_grid(result, m)
    return CaseRun(
        case,
        engine,
        result,
        time.perf_counter() - t0,
        None if error is None else str(error),
        slave_call_seconds=calls,
        log=log,
        steps=_steps(control, execution),
    )


def _steps(control: StepController | None, execution: Execution | None) -> StepStats:
    """The run's steps: the controller's record, or the fixed steps that ran."""
    if control is not None:
        return control.stats
    if execution is None:
        return StepStats()
    return StepStats.fixed(execution.steps_done, execution.step_size)


#: The column that says which rows of a step-controlled run are interpolated (1) and which are
#: the end of a step (0).
INTERPOLATED = "interpolated"


def on_output_grid(result: np.ndarray, m: MasterSettings) -> np.ndarray:
    """A step-controlled run's records (one row per accepted step) on the output points
    t0 + k·step that it reached, with the column `interpolated`."""
    times = np.asarray(result["time"], dtype=float)
    columns = [c for c in result.dtype.names or () if c != "time"]
    if times.size == 0:
        grid = times
    else:
        reached = round((times[-1] - m.start_time) / m.step + 1e-9)
        grid = m.start_time + np.arange(reached + 1) * m.step
    rows = np.column_stack([result[c] for c in columns]) if columns else np.zeros((times.size, 0))
    values, flag = resample(times, rows, grid, m.step / TICKS)
    dtype = (
        [("time", np.float64)] + [(c, np.float64) for c in columns] + [(INTERPOLATED, np.float64)]
    )
    out = np.zeros(grid.size, dtype=dtype)
    out["time"] = grid
    for j, c in enumerate(columns):
        out[c] = values[:, j]
    out[INTERPOLATED] = flag
    return out


def initial_inputs(case: Case) -> dict[str, dict[str, float]]:
    """The case's consistent inputs at t0 by component and FMI name: what our master's
    initialisation sets before the first step (solved in process, with the FMUs' own code)."""
    m = case.master
    layouts = layouts_for(m.n_agents, m.profile_points)
    slaves = make_slaves(case, Engine.direct, None, None)
    try:
        for slave in slaves.values():
            slave.setup(m.start_time)
        for name, slave in slaves.items():
            slave.set_parameters(case.parameters(name))
        execution = Execution(
            slaves=slaves,
            coupling=Coupling.of(layouts),
            start_time=m.start_time,
            step_size=m.step,
            n_steps=0,
            algorithm=make_algorithm(m.scheme, m.interpolate),
        )
        execution.initialize()
        inputs: dict[str, dict[str, float]] = {name: {} for name in slaves}
        for link in execution.coupling.links:
            values = slaves[link.dst].get(link.dst_names)
            inputs[link.dst].update(zip(link.dst_names, map(float, values), strict=True))
        return inputs
    finally:
        for slave in slaves.values():
            slave.finish()


def write_case(run: CaseRun, out_dir: Path) -> Path:
    """DIR/<case>/results.csv, atomically; partial when the case failed."""
    path = out_dir / run.case.name / "results.csv"
    write_results_csv(path, run.result)
    return path


def value_at(result: np.ndarray, column: str, t: float) -> float:
    """The recorded value nearest to time t, or NaN when t is outside the recorded range."""
    times = result["time"]
    if times.size == 0 or t < times[0] - 1e-9 or t > times[-1] + 1e-9:
        return math.nan
    return float(result[column][int(np.argmin(np.abs(times - t)))])


def fmus_for(case: Case, fmu_dir: Path, *, standalone: bool = False) -> dict[str, Path]:
    """Both FMUs built for the case's n and K (skipped when already built from these sources):
    in fmu_dir for the default sizes, else in fmu_dir/n<n>_K<K>; standalone ones in the
    `standalone` folder there (fmu_folder)."""
    from orchestrator.fmu.build import BuildOptions, build_fmu, fmu_folder

    options = BuildOptions(
        n_agents=case.master.n_agents,
        profile_points=case.master.profile_points,
        standalone=standalone,
    )
    out = fmu_folder(fmu_dir, options)
    return {model: build_fmu(model, options, out) for model in MODEL_CLASSES}


def run_scenario(
    scenario: Scenario,
    case_names: list[str] | None,
    engine: str,
    out_dir: Path,
    *,
    fmu_dir: Path = Path("build/fmus"),
    sink: Callable[[LogRecord], None] | None = None,
    progress: bool = True,
    on_case: Callable[[CaseRun], None] | None = None,
) -> list[CaseRun]:
    """Run the chosen cases (all by default) in order; each writes DIR/<case>/results.csv.

    A failing case is recorded with its error and the others still run.
    """
    names = case_names or list(scenario.cases)
    cases = [scenario.case(n) for n in names]
    # What a killed run left half-written (hidden temporary files, never final names) goes.
    for folder in (out_dir, *(Path(out_dir) / c.name for c in cases)):
        remove_stale(folder)
    runs = []
    # Each FMU is extracted once per process (see fmu.extract), not once per case.
    for case in cases:
        fmus = fmus_for(case, fmu_dir) if engine == Engine.fmi else None
        dirs = {name: extracted(path)[0] for name, path in fmus.items()} if fmus else None
        run = run_case(case, engine, fmus, sink=sink, progress=progress, unzip_dirs=dirs)
        write_case(run, out_dir)
        runs.append(run)
        if on_case is not None:
            on_case(run)
    return runs
