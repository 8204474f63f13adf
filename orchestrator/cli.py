"""The `dps-cosim` command line."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

from orchestrator.build import MODELS, BuildError, BuildOptions, build_fmu

app = typer.Typer(add_completion=False, no_args_is_help=True, help=__doc__)
console = Console()

DEFAULT_OUT = Path("build/fmus")


def _build(agents: int, profile_points: int, out: Path, force: bool) -> dict[str, Path]:
    try:
        options = BuildOptions(n_agents=agents, profile_points=profile_points)
        return {m: build_fmu(m, options, out, force=force) for m in MODELS}
    except BuildError as exc:
        console.print(f"[red]build failed:[/red] {exc}")
        raise typer.Exit(2) from exc


@app.command()
def build(
    agents: int = typer.Option(2, "--agents", help="number of agents n"),
    profile_points: int = typer.Option(101, "--profile-points", help="profile points K"),
    out: Path = typer.Option(DEFAULT_OUT, "--out", help="output folder"),
    force: bool = typer.Option(False, "--force", help="rebuild even if nothing changed"),
) -> None:
    """Build the FMUs (skipped when the sources and options are unchanged)."""
    for model, path in _build(agents, profile_points, out, force).items():
        console.print(f"{model}: {path}")


@app.command("plant-demo")
def plant_demo(
    stop_time: float = typer.Option(20.0, "--stop-time", help="end time [s]"),
    step: float = typer.Option(0.01, "--step", help="communication step h [s]"),
    out: Path = typer.Option(DEFAULT_OUT, "--out", help="FMU folder"),
) -> None:
    """Simulate the plant FMU with the paper's history and u = 0; print ‖w(t)‖."""
    from orchestrator.fmi import FmuError
    from orchestrator.plant_demo import run_plant_alone

    path = _build(2, 101, out, False)["plant"]
    try:
        rows = run_plant_alone(path, stop_time=stop_time, step=step)
    except FmuError as exc:
        console.print(f"[red]simulation failed:[/red] {exc}")
        raise typer.Exit(1) from exc
    table = Table(title="Plant FMU, paper history, u = 0 (no control)")
    table.add_column("t [s]", justify="right")
    table.add_column("‖w(t)‖", justify="right")
    for t, norm in rows:
        table.add_row(f"{t:g}", f"{norm:.6f}")
    console.print(table)


def main() -> None:
    """Entry point of the console script."""
    app()
