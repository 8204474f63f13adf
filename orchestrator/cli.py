"""The `dps-cosim` command line: build the FMUs, run scenarios, show the results.

Errors are turned into exit codes in one place (`main`): a refused input (a scenario, sweep or
export that does not validate, a bad option, a failed build) prints one line and exits 2; a run
whose case failed exits 1.
"""

from __future__ import annotations

import functools
import inspect
import sys
import time
from collections.abc import Callable
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from orchestrator.config.scenario import Limits
from orchestrator.config.sweep import COSTS
from orchestrator.errors import UsageError
from orchestrator.fmu.build import (
    MODELS,
    STANDALONE_FOLDER,
    BuildError,
    BuildOptions,
    FmuReport,
    build_fmu_report,
    fmu_folder,
    fmu_report,
)
from orchestrator.fmu.slave import LogRecord
from orchestrator.run.runner import Engine

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help=__doc__.split("\n\n")[0],
    # Errors reach `main`, which turns each kind into its exit code (no tracebacks).
    pretty_exceptions_enable=False,
)
# Wide enough for the summary table also when the output is a log file, not a terminal.
# No emoji codes: a value such as "fast:x:slow" is printed as it is (markup is escaped too).
console = Console(width=max(Console().width, 120), emoji=False)
err_console = Console(stderr=True, width=max(Console().width, 120), emoji=False)

DEFAULT_FMUS = Path("build/fmus")
STATUS_STYLE = {1: "yellow", 2: "yellow", 3: "red", 4: "bold red"}
STATUS_WORD = {0: "info", 1: "warning", 2: "discard", 3: "error", 4: "fatal"}


Cost = StrEnum("Cost", {k: k for k in COSTS})  # type: ignore[misc]

# The arguments and options several commands share, declared once.
ScenarioFile = Annotated[Path, typer.Argument(help="scenario TOML file")]
FmuDir = Annotated[Path, typer.Option("--fmus", help="where the FMUs are built")]
OutDir = Annotated[Path | None, typer.Option("--out", help="output folder (default: see above)")]
_DEFAULT_LIMITS = Limits()
MaxSteps = Annotated[
    int, typer.Option("--max-steps", min=1, help="refuse a case of more communication steps")
]
MaxInternal = Annotated[
    int,
    typer.Option(
        "--max-internal-steps", min=1, help="refuse a case of more internal steps of an FMU"
    ),
]
MaxMemory = Annotated[
    float,
    typer.Option("--max-memory", min=1.0, help="refuse a case whose delay history needs more MiB"),
]


TableDirs = Annotated[
    list[Path] | None,
    typer.Option(
        "--tables", help="a folder tables may also be read from, besides the scenario's (repeat)"
    ),
]


_LIMIT_OPTIONS = (
    ("max_steps", MaxSteps, _DEFAULT_LIMITS.max_steps),
    ("max_internal_steps", MaxInternal, _DEFAULT_LIMITS.max_internal_steps),
    ("max_memory", MaxMemory, _DEFAULT_LIMITS.max_memory_mib),
    ("tables", TableDirs, None),
)


def with_limits(command: Callable[..., None]) -> Callable[..., None]:
    """Give a command the options --max-steps, --max-internal-steps, --max-memory and
    --tables, declared here once; the command receives them as one `limits: Limits`."""
    signature = inspect.signature(command)
    options = [
        inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=default, annotation=kind)
        for name, kind, default in _LIMIT_OPTIONS
    ]

    @functools.wraps(command)
    def wrapper(*args: Any, **kwargs: Any) -> None:
        values = [kwargs.pop(name) for name, _, _ in _LIMIT_OPTIONS]
        limits = Limits(values[0], values[1], values[2], tuple(values[3] or ()))
        command(*args, limits=limits, **kwargs)

    kept = [p for p in signature.parameters.values() if p.name != "limits"]
    wrapper.__signature__ = signature.replace(parameters=[*kept, *options])  # type: ignore[attr-defined]
    del wrapper.__wrapped__  # typer reads the signature above, not the command's
    return wrapper


def _mib(n: int) -> str:
    return f"{n / 2**20:.1f} MiB"


def describe_fmu(report: FmuReport) -> str:
    """One line: the FMU, its kind, its sizes and its build time."""
    kind = "standalone" if report.standalone else "needs Python"
    line = f"{report.path} ({kind}): {_mib(report.zipped_bytes)}, {_mib(report.unpacked_bytes)} unpacked"
    if report.built_now:
        return f"{line}, built in {report.build_seconds:.1f} s"
    if report.build_seconds == report.build_seconds:  # not NaN: its build was recorded
        return f"{line}, unchanged (built in {report.build_seconds:.1f} s)"
    return line


def _sink(verbose: bool):
    def show(record: LogRecord) -> None:
        if record.status >= 1 or verbose:
            style = STATUS_STYLE.get(record.status, "dim")
            word = STATUS_WORD.get(record.status, str(record.status))
            err_console.print(
                f"[{style}]{record.instance} {word}:[/{style}] {escape(record.message)}",
                highlight=False,
            )

    return show


def summary_table(summary: dict) -> Table:
    """A terminal-width table of the summary: ‖w(t)‖ at the report times, ratios, wall time."""
    from orchestrator.report.summary import report_columns

    times, ref = report_columns(summary)
    table = Table(title=f"scenario {summary['scenario']} ({summary['engine']} engine)")
    table.add_column("case")
    table.add_column("status")
    for t in times:
        table.add_column(f"‖w({t})‖", justify="right")
    table.add_column(f"∫‖w‖²/{ref}", justify="right")
    table.add_column(f"∫|u|²/{ref}", justify="right")
    table.add_column("wall s", justify="right")

    def f(x, spec=".4f"):
        return "–" if x is None else format(x, spec)

    for name, c in summary["cases"].items():
        r = c["ratios_to_fixed"]
        status = "ok" if c["status"] == "ok" else "[red]failed[/red]"
        table.add_row(
            name,
            status,
            *(f(c["w_norm_at"].get(t)) for t in times),
            f(r.get("int_w2"), ".3f"),
            f(r.get("int_u2"), ".3f"),
            f"{c['wall_seconds']:.1f}",
        )
    return table


@app.command()
def build(
    agents: int = typer.Option(2, "--agents", help="number of agents n"),
    profile_points: int = typer.Option(101, "--profile-points", help="profile points K"),
    out: Path | None = typer.Option(
        None,
        "--out",
        help=f"output folder (default {DEFAULT_FMUS}; other sizes in its n<n>_K<K>/, standalone ones "
        f"in {STANDALONE_FOLDER}/ there)",
    ),
    force: bool = typer.Option(False, "--force", help="rebuild even if nothing changed"),
    standalone: bool = typer.Option(
        False,
        "--standalone",
        help="FMUs that carry their own Python (the interpreter, the modules the model imports, "
        "numpy): they run where no Python is installed",
    ),
) -> None:
    """Build both FMUs (skipped when the sources and options are unchanged); print each one's
    size and build time."""
    options = BuildOptions(n_agents=agents, profile_points=profile_points, standalone=standalone)
    # Where `run` looks for FMUs of these sizes (fmus_for): other sizes never replace the defaults.
    folder = out or fmu_folder(DEFAULT_FMUS, options)
    for model in MODELS:
        report = build_fmu_report(model, options, folder, force=force)
        console.print(f"{model}: {escape(describe_fmu(report))}", highlight=False)


@app.command()
@with_limits
def run(
    scenario: ScenarioFile,
    case: list[str] = typer.Option(None, "--case", help="case to run (repeat; default: all)"),
    out: OutDir = None,
    engine: Engine = typer.Option(
        Engine.fmi, "--engine", help="fmi (the FMUs through fmpy) or direct"
    ),
    fmus: FmuDir = DEFAULT_FMUS,
    limits: Limits = _DEFAULT_LIMITS,
    figures: bool = typer.Option(True, "--figures/--no-figures", help="draw the figures"),
    verbose: bool = typer.Option(False, "--verbose", help="show every FMU log message"),
) -> None:
    """Run a scenario's cases; write results.csv per case, summary.json/.md and figures
    (into --out, default results/<scenario>)."""
    from orchestrator.config.scenario import load_scenario
    from orchestrator.report.summary import summary_dict, write_summary
    from orchestrator.run.runner import run_scenario

    sc = load_scenario(scenario, limits)
    for name in case or []:
        sc.case(name)
    out_dir = out or Path("results") / sc.name

    def report(r) -> None:
        if r.ok:
            console.print(f"[green]✓[/green] {escape(r.case.name)}: {r.wall_seconds:.1f} s")
        else:
            console.print(
                f"[red]✗ {escape(r.case.name)} failed:[/red] {escape(str(r.error))}",
                highlight=False,
            )

    t0 = time.perf_counter()
    runs = run_scenario(
        sc, case or None, engine, out_dir, fmu_dir=fmus, sink=_sink(verbose), on_case=report
    )
    summary = summary_dict(sc.name, engine, runs, sc.report)
    write_summary(out_dir, summary)
    t_cases = time.perf_counter() - t0
    drawing: dict[str, float] = {}
    if figures:
        from orchestrator.report.figures import GIF_NAME, draw_figures

        first = runs[0].case
        drawn = draw_figures(
            out_dir,
            out_dir / "figures",
            report=sc.report,
            l=first.plant["l"],
            eps=first.plant["eps"],
            seconds=drawing,
        )
        console.print(f"figures: {len(drawn)} written to {escape(str(out_dir / 'figures'))}")
        total = time.perf_counter() - t0
        t_figures = sum(drawing.values())
        t_gif = drawing.get(GIF_NAME, 0.0)
        console.print(
            f"time: {total:.1f} s: cases and summary {t_cases:.1f} s, figures {t_figures:.1f} s "
            f"({t_figures / total:.0%} of it; the GIF {t_gif:.1f} s, {t_gif / total:.0%})",
            highlight=False,
        )
    console.print(summary_table(summary))
    console.print(escape(summary["claims"]["verdict"]), highlight=False)
    console.print(f"results: {escape(str(out_dir))} (full table in summary.md)")
    if any(not r.ok for r in runs):
        raise typer.Exit(1)


@app.command()
def readme(
    run_dir: Path = typer.Argument(Path("results/paper"), help="a finished run folder"),
    readme_path: Path = typer.Option(Path("README.md"), "--readme", help="README to update"),
    images: Path = typer.Option(Path("docs/figures"), "--images", help="where PNG copies go"),
) -> None:
    """Copy a run's PNG figures next to the README and rewrite its results section."""
    import json

    from orchestrator.files import write_bytes, write_text
    from orchestrator.report.readme import replace_block, results_block

    summary = json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))
    images.mkdir(parents=True, exist_ok=True)
    pngs = sorted((run_dir / "figures").glob("*.png"))
    from orchestrator.report.figures import GIF_NAME

    gif = run_dir / "figures" / GIF_NAME
    for p in [*pngs, *([gif] if gif.is_file() else [])]:
        write_bytes(images / p.name, p.read_bytes())  # atomic, like every file we write
    rel = (
        images.relative_to(readme_path.parent)
        if images.is_relative_to(readme_path.parent)
        else images
    )
    block = results_block(summary, pngs, gif if gif.is_file() else None, rel)
    try:
        text = replace_block(
            readme_path.read_text(encoding="utf-8"), "results", block, "dps-cosim readme"
        )
    except ValueError as exc:
        raise UsageError(f"{readme_path}: {exc}") from exc
    write_text(readme_path, text)
    console.print(
        f"updated {escape(str(readme_path))} and {len(pngs)} figures in {escape(str(images))}"
    )


@app.command()
def docs(
    check: bool = typer.Option(False, "--check", help="only report READMEs that are not current"),
    root: Path = typer.Option(Path("."), "--root", help="the project's folder"),
) -> None:
    """Rewrite the variable tables and connections in the READMEs from the models' tables."""
    from orchestrator.files import write_text
    from orchestrator.report.readme import render, stale

    if check:
        old = stale(root)
        for p in old:
            console.print(f"not current: {escape(str(p))} (run `dps-cosim docs`)")
        raise typer.Exit(1 if old else 0)
    for path, text in render(root).items():
        if path.read_text(encoding="utf-8") != text:
            write_text(path, text)
            console.print(f"updated {escape(str(path))}")


@app.command()
@with_limits
def analyze(
    scenario: ScenarioFile,
    case: str = typer.Option(..., "--case", help="the case to analyse"),
    out: OutDir = None,
    engine: Engine = typer.Option(
        Engine.direct, "--engine", help="engine for the trajectory: direct or fmi"
    ),
    fmus: FmuDir = DEFAULT_FMUS,
    limits: Limits = _DEFAULT_LIMITS,
    grid: int = typer.Option(25, "--grid", help="points per axis of the decay map"),
) -> None:
    """Theorem 1's certificate along the case's trajectory, and the frozen-position decay map
    (into --out, default results/<scenario>/analysis/<case>)."""
    from orchestrator.config.scenario import load_scenario
    from orchestrator.report.analysis import analyze_case
    from orchestrator.run.runner import fmus_for, run_case

    c = load_scenario(scenario, limits).case(case)
    paths = fmus_for(c, fmus) if engine == Engine.fmi else None
    run = run_case(c, engine, paths, sink=_sink(False), progress=True)
    if not run.ok:
        err_console.print(f"[red]the case failed:[/red] {escape(str(run.error))}")
        raise typer.Exit(1)
    out_dir = out or Path("results") / scenario.stem / "analysis" / case
    report = analyze_case(c, run, out_dir, grid_points=grid)
    console.print(escape(report["certificate"]["verdict"]), highlight=False)
    decay = report["decay"]
    if "alpha_at_theta0" in decay:
        console.print(f"frozen-position decay rate at θ0: α = {decay['alpha_at_theta0']:.5f} 1/s")
    if "best_fixed_placement" in decay:
        b = decay["best_fixed_placement"]
        console.print(
            f"best fixed placement: θ = ({b[0]:.3f}, {b[1]:.3f}), α = {decay['alpha_best']:.5f} 1/s"
        )
    console.print(
        f"written: {escape(str(out_dir / 'analysis.json'))} and {len(report['figures'])} figures"
    )


def _best_table(result, top: int = 5) -> Table:
    """The `top` runs of lowest cost, best first."""
    import math

    from orchestrator.config.sweep import short_value

    cost = result.cost
    ok = sorted(
        (r for r in result.rows if r.status == "ok" and math.isfinite(r.metrics[cost])),
        key=lambda r: (r.metrics[cost], r.index),
    )[:top]
    table = Table(title=f"sweep {result.sweep.name}: lowest {COSTS[cost]}")
    table.add_column("run")
    params = [p.path for p in result.sweep.params]
    for p in params:
        table.add_column(p, justify="right")
    for key, label in (("w_norm_end", "‖w(T)‖"), ("int_w2", "∫‖w‖² dt"), ("int_u2", "∫|u|² dt")):
        table.add_column(label + (" ◂" if key == cost else ""), justify="right")
    for k, r in enumerate(ok):
        style = "bold green" if k == 0 else None
        table.add_row(
            r.run_id,
            *(escape(short_value(r.values[p])) for p in params),
            *(f"{r.metrics[m]:.5g}" for m in ("w_norm_end", "int_w2", "int_u2")),
            style=style,
        )
    return table


@app.command()
@with_limits
def sweep(
    sweep_file: Path = typer.Argument(..., help="sweep TOML file"),
    scheduler: str = typer.Option(
        None,
        "--scheduler",
        help="dask scheduler address tcp://host:port (default: a local cluster)",
    ),
    workers: int = typer.Option(
        None,
        "--workers",
        help="local worker processes (default: one per core); with --scheduler, wait for this many",
    ),
    out: OutDir = None,
    resume: bool = typer.Option(False, "--resume", help="skip the runs whose manifest row is ok"),
    cost: Cost = typer.Option(
        None, "--cost", help="the cost runs are ranked by (default: the file's, else int_w2)"
    ),
    fmus: FmuDir = DEFAULT_FMUS,
    limits: Limits = _DEFAULT_LIMITS,
    recycle: int = typer.Option(
        100, "--recycle", help="replace each worker process after this many runs (0: never)"
    ),
    set_: list[str] = typer.Option(
        None,
        "--set",
        help="PATH=VALUE set for every run, over the file's [overrides] (repeat), e.g. "
        "master.stop_time=5",
    ),
) -> None:
    """Run a parameter study: every sample of the design is one run on a dask worker (into
    --out, default results/sweeps/<name>)."""
    import tomllib

    from orchestrator.sweep import load_sweep, run_sweep
    from orchestrator.sweep.run import describe

    extra = {}
    for item in set_ or []:
        key, eq, text = item.partition("=")
        if not eq or not key.strip():
            raise UsageError(f"--set {item!r}: write PATH=VALUE")
        try:
            extra[key.strip()] = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            extra[key.strip()] = text.strip()  # a bare word is a string: agents.law=fixed

    if workers is not None and workers < 1:
        raise UsageError(f"--workers {workers}: at least one worker is needed")
    sw = load_sweep(sweep_file, extra, limits)
    out_dir = out or Path("results") / "sweeps" / sw.name
    if (out_dir / "manifest.csv").is_file() and not resume:
        console.print(
            f"{escape(str(out_dir))} holds an earlier manifest: every run is done again "
            "(--resume keeps the ok ones)"
        )
    where = scheduler or f"a local cluster of {workers or 'one per core'} worker processes"
    console.print(
        f"sweep {escape(sw.name)}: {len(sw.samples)} runs ({sw.design}) of "
        f"{escape(sw.scenario.path.name)}:{escape(sw.case_name)}, engine {sw.engine}, on "
        f"{escape(where)}"
    )

    def report(row) -> None:
        if row.status == "failed":
            console.print(
                f"[red]✗ {row.run_id} failed[/red] ({escape(describe(row))}): "
                f"{escape(str(row.error))}",
                highlight=False,
            )

    try:
        result = run_sweep(
            sw,
            out_dir,
            scheduler=scheduler,
            workers=workers,
            resume=resume,
            fmu_dir=fmus,
            cost=cost.value if cost is not None else None,
            recycle=recycle or None,
            console=console,
            on_run=report,
        )
    except (OSError, TimeoutError) as exc:
        raise ClusterError(str(exc)) from exc
    except KeyboardInterrupt:
        err_console.print(
            f"interrupted: {escape(str(out_dir / 'manifest.csv'))} keeps the finished runs; "
            "--resume goes on from there"
        )
        raise typer.Exit(130) from None
    n_ok = sum(r.status == "ok" for r in result.rows)
    kept = f", {len(result.skipped)} kept from the manifest" if result.skipped else ""
    console.print(
        f"{len(result.rows)} runs: {n_ok} ok, {len(result.failed)} failed "
        f"({len(result.executed)} run now{kept}) in {result.wall_seconds:.1f} s"
    )
    best = result.best
    if best is not None:
        console.print(_best_table(result))
        console.print(
            f"best ({COSTS[result.cost]} = {best.metrics[result.cost]:.5g}): run {best.run_id}, "
            f"{escape(describe(best))}",
            highlight=False,
        )
    else:
        console.print("[red]no run succeeded[/red]")
    if result.heatmap is not None:
        console.print(f"heat map: {escape(str(result.heatmap))}")
    console.print(
        f"manifest: {escape(str(result.manifest))}; runs in {escape(str(out_dir / 'runs'))}"
    )
    if result.failed:
        raise typer.Exit(1)


@app.command()
@with_limits
def export(
    scenario: ScenarioFile,
    case: str = typer.Option(..., "--case", help="the case to export"),
    out: OutDir = None,
    fmus: FmuDir = DEFAULT_FMUS,
    limits: Limits = _DEFAULT_LIMITS,
    standalone: bool = typer.Option(
        False,
        "--standalone",
        help="export standalone FMUs (built into --fmus' standalone/ folder): they carry their "
        "own Python",
    ),
) -> None:
    """Export a case for other tools, into --out (default results/<scenario>/export/<case>):
    <case>.ssp (SSP 1.0, the system's outputs connected), <case>.flat.ssp (outputs left
    unconnected: libcosim and ecos), OspSystemStructure.xml, and FMUs whose defaults are the
    case (for tools that drop an SSP's parameters)."""
    from orchestrator.config.scenario import load_scenario
    from orchestrator.export.systems import export_case
    from orchestrator.run.runner import fmus_for

    sc = load_scenario(scenario, limits)
    c = sc.case(case)
    paths = fmus_for(c, fmus, standalone=standalone)
    out_dir = out or Path("results") / sc.name / "export" / case
    written = export_case(c, paths, out_dir)
    for component, path in written.fmus.items():
        console.print(f"{component}: {escape(describe_fmu(fmu_report(path)))}", highlight=False)
    m = c.master
    console.print(f"SSP: {escape(str(written.ssp))}", highlight=False)
    console.print(f"SSP for libcosim and ecos: {escape(str(written.flat_ssp))}", highlight=False)
    console.print(
        f"OSP: {escape(str(written.osp))} (with the case's FMUs beside it)", highlight=False
    )
    # ecos steps while t + h <= stop with t summed in floating point: give it half a step more.
    console.print(
        escape(
            f"ecos: ecos simulate --path {written.flat_ssp} --stepSize {m.step!r} "
            f"--stopTime {m.stop_time + m.step / 2!r} --parameterSet {c.name}"
        ),
        highlight=False,
        soft_wrap=True,  # a command to copy: never broken across lines
    )


class ClusterError(UsageError):
    """No dask cluster could be reached or started."""

    label = "no cluster"


def _label(exc: BaseException) -> str:
    """The words before an error's message: 'scenario refused', 'build failed', …"""
    label = getattr(type(exc), "label", None)
    if label:
        return str(label)
    return "build failed" if isinstance(exc, BuildError) else "refused"


#: The errors main() reports in one line, and their exit code.
REFUSALS: tuple[type[BaseException], ...] = (UsageError, BuildError)


def invoke(args: list[str] | None = None) -> int:
    """Run one command (`args`, default sys.argv[1:]) and return its exit code: each kind of
    error is turned into its code here, in this one place (a refused input → 2 with one line
    on stderr; typer's own usage errors → 2; a failed case → 1)."""
    try:
        app(args=args, prog_name="dps-cosim")
        return 0
    except SystemExit as exc:  # typer ends every command (and usage errors) with sys.exit
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except REFUSALS as exc:
        # One line, never wrapped: a log or a script reads it whole.
        err_console.print(
            f"[red]{escape(_label(exc))}:[/red] {escape(str(exc))}", highlight=False, soft_wrap=True
        )
        return 2


def main() -> None:
    """Entry point of the console script: `invoke`, then exit with its code."""
    sys.exit(invoke())


if __name__ == "__main__":
    main()
