"""The `dps-cosim` command line: build the FMUs, run scenarios, show the results."""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from orchestrator.build import MODELS, BuildError, BuildOptions, build_fmu
from orchestrator.fmi import LogRecord

app = typer.Typer(add_completion=False, no_args_is_help=True, help=__doc__)
# Wide enough for the summary table also when the output is a log file, not a terminal.
console = Console(width=max(Console().width, 120))
err_console = Console(stderr=True, width=max(Console().width, 120))

DEFAULT_FMUS = Path("build/fmus")
STATUS_STYLE = {1: "yellow", 2: "yellow", 3: "red", 4: "bold red"}
STATUS_WORD = {0: "info", 1: "warning", 2: "discard", 3: "error", 4: "fatal"}


def _build(agents: int, profile_points: int, out: Path, force: bool) -> dict[str, Path]:
    try:
        options = BuildOptions(n_agents=agents, profile_points=profile_points)
        return {m: build_fmu(m, options, out, force=force) for m in MODELS}
    except BuildError as exc:
        err_console.print(f"[red]build failed:[/red] {escape(str(exc))}")
        raise typer.Exit(2) from exc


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
    table = Table(title=f"scenario {summary['scenario']} ({summary['engine']} engine)")
    table.add_column("case")
    table.add_column("status")
    for t in ("0", "5", "10", "15", "20"):
        table.add_column(f"‖w({t})‖", justify="right")
    table.add_column("∫‖w‖²/fixed", justify="right")
    table.add_column("∫|u|²/fixed", justify="right")
    table.add_column("wall s", justify="right")

    def f(x, spec=".4f"):
        return "–" if x is None else format(x, spec)

    for name, c in summary["cases"].items():
        r = c["ratios_to_fixed"]
        status = "ok" if c["status"] == "ok" else "[red]failed[/red]"
        table.add_row(
            name,
            status,
            *(f(c["w_norm_at"].get(t)) for t in ("0", "5", "10", "15", "20")),
            f(r.get("int_w2"), ".3f"),
            f(r.get("int_u2"), ".3f"),
            f"{c['wall_seconds']:.1f}",
        )
    return table


@app.command()
def build(
    agents: int = typer.Option(2, "--agents", help="number of agents n"),
    profile_points: int = typer.Option(101, "--profile-points", help="profile points K"),
    out: Path = typer.Option(DEFAULT_FMUS, "--out", help="output folder"),
    force: bool = typer.Option(False, "--force", help="rebuild even if nothing changed"),
) -> None:
    """Build both FMUs (skipped when the sources and options are unchanged)."""
    for model, path in _build(agents, profile_points, out, force).items():
        console.print(f"{model}: {path}")


@app.command()
def run(
    scenario: Path = typer.Argument(..., help="scenario TOML file"),
    case: list[str] = typer.Option(None, "--case", help="case to run (repeat; default: all)"),
    out: Path = typer.Option(None, "--out", help="results folder (default results/<scenario>)"),
    engine: str = typer.Option("fmi", "--engine", help="fmi (the FMUs through fmpy) or direct"),
    fmus: Path = typer.Option(DEFAULT_FMUS, "--fmus", help="where the FMUs are built"),
    figures: bool = typer.Option(True, "--figures/--no-figures", help="draw the figures"),
    verbose: bool = typer.Option(False, "--verbose", help="show every FMU log message"),
) -> None:
    """Run a scenario's cases; write results.csv per case, summary.json/.md and figures."""
    from orchestrator.runner import ENGINES, run_scenario
    from orchestrator.scenario import ScenarioError, load_scenario
    from orchestrator.summary import summary_dict, write_summary

    if engine not in ENGINES:
        err_console.print(f"[red]--engine {engine!r}:[/red] choose one of {', '.join(ENGINES)}")
        raise typer.Exit(2)
    try:
        sc = load_scenario(scenario)
        for name in case or []:
            sc.case(name)
    except ScenarioError as exc:
        err_console.print(f"[red]scenario refused:[/red] {escape(str(exc))}")
        raise typer.Exit(2) from exc
    out_dir = out or Path("results") / sc.name

    def report(r) -> None:
        if r.ok:
            console.print(f"[green]✓[/green] {r.case.name}: {r.wall_seconds:.1f} s")
        else:
            console.print(
                f"[red]✗ {r.case.name} failed:[/red] {escape(str(r.error))}", highlight=False
            )

    try:
        runs = run_scenario(
            sc, case or None, engine, out_dir, fmu_dir=fmus, sink=_sink(verbose), on_case=report
        )
    except BuildError as exc:
        err_console.print(f"[red]build failed:[/red] {escape(str(exc))}")
        raise typer.Exit(2) from exc
    summary = summary_dict(sc.name, engine, runs)
    write_summary(out_dir, summary)
    if figures:
        from orchestrator.figures import draw_figures

        first = runs[0].case
        drawn = draw_figures(
            out_dir, out_dir / "figures", l=first.plant["l"], eps=first.plant["eps"]
        )
        console.print(f"figures: {len(drawn)} written to {out_dir / 'figures'}")
    console.print(summary_table(summary))
    console.print(escape(summary["claims"]["verdict"]), highlight=False)
    console.print(f"results: {out_dir} (full table in summary.md)")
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

    from orchestrator.observers import write_text_atomic
    from orchestrator.summary import summary_markdown

    summary = json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))
    images.mkdir(parents=True, exist_ok=True)
    pngs = sorted((run_dir / "figures").glob("*.png"))
    for p in pngs:
        shutil.copy2(p, images / p.name)
    gif = run_dir / "figures" / "agents.gif"
    if gif.is_file():
        shutil.copy2(gif, images / gif.name)
    rel = (
        images.relative_to(readme_path.parent)
        if images.is_relative_to(readme_path.parent)
        else images
    )
    block = ["<!-- results:start (written by `dps-cosim readme`; do not edit) -->", ""]
    block.append(f"Scenario `{summary['scenario']}`, engine `{summary['engine']}`:\n")
    block.append(summary_markdown(summary))
    for p in pngs:
        block.append(f"![{p.stem}]({rel / p.name})\n")
    if gif.is_file():
        block.append(f"![agents moving over the field]({rel / gif.name})\n")
    block.append("<!-- results:end -->")
    text = readme_path.read_text(encoding="utf-8")
    start = text.find("<!-- results:start")
    end = text.find("<!-- results:end -->")
    if start < 0 or end < 0:
        err_console.print(f"[red]{readme_path} has no results markers[/red]")
        raise typer.Exit(2)
    new = text[:start] + "\n".join(block) + text[end + len("<!-- results:end -->") :]
    write_text_atomic(readme_path, new)
    console.print(f"updated {readme_path} and {len(pngs)} figures in {images}")


@app.command()
def analyze(
    scenario: Path = typer.Argument(..., help="scenario TOML file"),
    case: str = typer.Option(..., "--case", help="the case to analyse"),
    out: Path = typer.Option(
        None, "--out", help="folder (default results/<scenario>/analysis/<case>)"
    ),
    engine: str = typer.Option(
        "direct", "--engine", help="engine for the trajectory: direct or fmi"
    ),
    fmus: Path = typer.Option(DEFAULT_FMUS, "--fmus", help="where the FMUs are built"),
    grid: int = typer.Option(25, "--grid", help="points per axis of the decay map"),
) -> None:
    """Theorem 1's certificate along the case's trajectory, and the frozen-position decay map."""
    from orchestrator.analysis import analyze_case
    from orchestrator.runner import fmus_for, run_case
    from orchestrator.scenario import ScenarioError, load_scenario

    try:
        c = load_scenario(scenario).case(case)
    except ScenarioError as exc:
        err_console.print(f"[red]scenario refused:[/red] {escape(str(exc))}")
        raise typer.Exit(2) from exc
    paths = fmus_for(c, fmus) if engine == "fmi" else None
    run = run_case(c, engine, paths, sink=_sink(False), progress=True, base_dir=scenario.parent)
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
    console.print(f"written: {out_dir / 'analysis.json'} and {len(report['figures'])} figures")


def _best_table(result, top: int = 5) -> Table:
    """The `top` runs of lowest cost, best first."""
    import math

    from orchestrator.sweep import COSTS
    from orchestrator.sweep.design import short_value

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
    out: Path = typer.Option(None, "--out", help="results folder (default results/sweeps/<name>)"),
    resume: bool = typer.Option(False, "--resume", help="skip the runs whose manifest row is ok"),
    cost: str = typer.Option(
        None, "--cost", help="int_w2, int_u2 or w_norm_end (default: the file's, else int_w2)"
    ),
    fmus: Path = typer.Option(DEFAULT_FMUS, "--fmus", help="where the FMUs are built"),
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
    """Run a parameter study: every sample of the design is one run on a dask worker."""
    import tomllib

    from orchestrator.sweep import COSTS, SweepError, load_sweep, run_sweep
    from orchestrator.sweep.run import describe

    extra = {}
    for item in set_ or []:
        key, eq, text = item.partition("=")
        if not eq or not key.strip():
            err_console.print(f"[red]--set {escape(item)!r}:[/red] write PATH=VALUE")
            raise typer.Exit(2)
        try:
            extra[key.strip()] = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            extra[key.strip()] = text.strip()  # a bare word is a string: agents.law=fixed

    if cost is not None and cost not in COSTS:
        err_console.print(f"[red]--cost {escape(cost)!r}:[/red] choose one of {', '.join(COSTS)}")
        raise typer.Exit(2)
    if workers is not None and workers < 1:
        err_console.print(f"[red]--workers {workers}:[/red] at least one worker is needed")
        raise typer.Exit(2)
    try:
        sw = load_sweep(sweep_file, extra)
    except SweepError as exc:
        err_console.print(f"[red]sweep refused:[/red] {escape(str(exc))}")
        raise typer.Exit(2) from exc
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
            cost=cost,
            recycle=recycle or None,
            console=console,
            on_run=report,
        )
    except BuildError as exc:
        err_console.print(f"[red]build failed:[/red] {escape(str(exc))}")
        raise typer.Exit(2) from exc
    except (OSError, TimeoutError) as exc:
        err_console.print(f"[red]no cluster:[/red] {escape(str(exc))}")
        raise typer.Exit(2) from exc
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
def export(
    scenario: Path = typer.Argument(..., help="scenario TOML file"),
    case: str = typer.Option(..., "--case", help="the case to export"),
    out: Path = typer.Option(
        None, "--out", help="folder (default results/<scenario>/export/<case>)"
    ),
    fmus: Path = typer.Option(DEFAULT_FMUS, "--fmus", help="where the FMUs are built"),
) -> None:
    """Export a case for other tools: <case>.ssp (SSP 1.0) and OspSystemStructure.xml (libcosim)."""
    from orchestrator.export import ExportError, export_case
    from orchestrator.runner import fmus_for
    from orchestrator.scenario import ScenarioError, load_scenario

    try:
        sc = load_scenario(scenario)
        c = sc.case(case)
    except ScenarioError as exc:
        err_console.print(f"[red]scenario refused:[/red] {escape(str(exc))}")
        raise typer.Exit(2) from exc
    try:
        paths = fmus_for(c, fmus)
    except BuildError as exc:
        err_console.print(f"[red]build failed:[/red] {escape(str(exc))}")
        raise typer.Exit(2) from exc
    out_dir = out or Path("results") / sc.name / "export" / case
    try:
        written = export_case(c, paths, out_dir)
    except ExportError as exc:
        err_console.print(f"[red]export refused:[/red] {escape(str(exc))}")
        raise typer.Exit(2) from exc
    m = c.master
    console.print(f"SSP: {escape(str(written.ssp))}", highlight=False)
    console.print(f"OSP: {escape(str(written.osp))} (with both FMUs beside it)", highlight=False)
    # ecos steps while t + h <= stop with t summed in floating point: give it half a step more.
    console.print(
        escape(
            f"ecos: ecos simulate --path {written.ssp} --stepSize {m.step!r} "
            f"--stopTime {m.stop_time + m.step / 2!r} --parameterSet {c.name}"
        ),
        highlight=False,
    )


def main() -> None:
    """Entry point of the console script.

    The process leaves with os._exit once the command has finished and flushed: in a Python
    host, the exit-time teardown of pythonfmu's libraries has been seen to abort the process
    ("corrupted double-linked list") after everything was written, turning a finished run
    into a failed exit code. Everything the commands write is closed (and renamed into place)
    before this point.
    """
    try:
        app()
        code = 0
    except SystemExit as exc:  # typer ends every command (and usage errors) with sys.exit
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    from orchestrator.runner import remove_extractions

    remove_extractions()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    main()
