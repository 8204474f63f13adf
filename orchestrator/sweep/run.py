"""The client side of a sweep: FMUs built once, runs on dask workers, the manifest kept current.

Every pending sample becomes one task (`worker.execute_run`) on a dask.distributed cluster:
a LocalCluster of worker *processes* (pythonfmu holds the GIL, so threads would not run in
parallel) or the scheduler given by address. Results arrive through `as_completed`; after
each one the manifest is rewritten atomically, so a crash keeps every finished row and
`resume=True` skips the runs whose row says ok.

Workers are recycled by count: a worker plugin (`worker.Recycler`, registered by the client,
so it also reaches the workers of `--scheduler` and those that join later) restarts each
worker process through its nanny after `recycle` runs, between two runs. Restarted processes
extract the FMUs again, once. A second plugin (`worker.Lean`) stops each worker's statistical
profiler and slows its monitors, which otherwise cost a run 15–20 %.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import os
import time
import uuid
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rich.markup import escape
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from orchestrator.config.sweep import COSTS, short_value
from orchestrator.files import remove_stale, write_text
from orchestrator.report.heatmap import best_row, draw_heatmap
from orchestrator.run.runner import fmus_for
from orchestrator.sweep.manifest import Row, read_manifest, write_manifest
from orchestrator.sweep.worker import KEY_PREFIX, Lean, Outcome, Recycler, Task, execute_run

if TYPE_CHECKING:
    from collections.abc import Callable, Iterator

    from rich.console import Console

    from orchestrator.sweep.design import Sweep

#: The LocalCluster's dask config: no worker profiler, slower monitors (see worker.Lean).
QUIET_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
}

#: Runs a worker process does before it is replaced by a fresh one.
DEFAULT_RECYCLE = 100


@dataclass
class SweepResult:
    """What a sweep produced: one row per sample, in design order."""

    sweep: Sweep
    out_dir: Path
    cost: str
    rows: list[Row]
    #: Outcomes of the runs executed by this call (not those kept by resume).
    executed: list[Outcome] = field(default_factory=list)
    #: Run ids kept from an earlier manifest because their row said ok.
    skipped: list[str] = field(default_factory=list)
    heatmap: Path | None = None
    #: The whole call, and the part from the first submission to the last result.
    wall_seconds: float = 0.0
    run_seconds: float = 0.0

    @property
    def failed(self) -> list[Row]:
        """The rows of failed runs."""
        return [r for r in self.rows if r.status == "failed"]

    @property
    def best(self) -> Row | None:
        """The ok run of lowest cost."""
        return best_row(self.rows, self.cost)

    @property
    def manifest(self) -> Path:
        """DIR/manifest.csv."""
        return self.out_dir / "manifest.csv"


@contextmanager
def open_client(
    scheduler: str | None = None,
    workers: int | None = None,
    timeout: float = 30.0,
) -> Iterator[Any]:
    """A dask Client: to `scheduler` (waiting for `workers` workers, at least one), or to a new
    LocalCluster of `workers` single-threaded worker processes (one per core by default)."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        client = Client(scheduler, timeout=timeout)
        try:
            client.wait_for_workers(max(1, workers or 1), timeout=timeout)
            yield client
        finally:
            client.close()
        return
    with dask.config.set(QUIET_CONFIG):  # the nannies hand it on to their worker processes
        cluster = LocalCluster(
            n_workers=workers or os.cpu_count() or 1,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",  # its HTTP server (no dashboard: bokeh is not installed)
            # Not the nanny's warning at every recycled worker; a failed run has its own row.
            silence_logs=logging.ERROR,
        )
    try:
        client = Client(cluster)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


def _lost(run_id: str, exc: BaseException) -> Outcome:
    """The outcome of a task that raised or whose worker died."""
    nan = math.nan
    message = str(exc) or repr(exc)
    return Outcome(
        run_id, "failed", f"worker exception: {type(exc).__name__}: {message}",
        nan, nan, nan, nan, nan, "", 0,
    )  # fmt: skip


def _json_safe(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_json_safe(v) for v in x]
    return x


def write_summary(result: SweepResult) -> Path:
    """DIR/sweep.json: the sweep's design, the counts and the best run."""
    s, best = result.sweep, result.best
    data = {
        "sweep": s.name,
        "description": s.description,
        "file": str(s.path),
        "scenario": str(s.scenario.path),
        "case": s.case_name,
        "engine": s.engine,
        "design": s.design,
        "samples": s.n_samples,
        "seed": s.seed,
        "parameters": [p.path for p in s.params],
        "overrides": {k: v for k, v in s.overrides.items()},
        "cost": result.cost,
        "runs": len(result.rows),
        "ok": sum(r.status == "ok" for r in result.rows),
        "failed": len(result.failed),
        "best": None
        if best is None
        else {
            "run_id": best.run_id,
            "values": best.values,
            "metrics": best.metrics,
        },
    }
    path = result.out_dir / "sweep.json"
    write_text(path, json.dumps(_json_safe(data), indent=2, default=str) + "\n")
    return path


def run_sweep(
    sweep: Sweep,
    out_dir: Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    client: Any = None,
    resume: bool = False,
    fmu_dir: Path = Path("build/fmus"),
    cost: str | None = None,
    recycle: int | None = DEFAULT_RECYCLE,
    progress: bool = True,
    console: Console | None = None,
    on_run: Callable[[Row], None] | None = None,
    task: Callable[[Task], Outcome] = execute_run,
    connect_timeout: float = 30.0,
    timeout: float | None = None,
) -> SweepResult:
    """Run every sample of the sweep (or, with `resume`, those not yet ok) and write
    DIR/runs/<run_id>.csv, DIR/manifest.csv, DIR/heatmap.png and DIR/sweep.json.

    `client` is an existing dask Client to use; otherwise one is opened (`open_client`) for
    the call. Each worker process is replaced after `recycle` runs (None: never). A failed
    run, whatever the reason, is recorded with its message; the sweep goes on. `task` is the
    function a worker runs per sample (tests replace it). With `timeout` (seconds) the runs not
    done by then stay pending in the manifest and TimeoutError is raised.
    """
    from distributed import as_completed

    t_start = time.perf_counter()
    cost = cost or sweep.cost
    if cost not in COSTS:
        raise ValueError(f"unknown cost {cost!r}; costs are {', '.join(COSTS)}")
    out_dir = Path(out_dir)
    runs_dir = out_dir / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    # A killed sweep may have left temporary files of the atomic writer behind.
    remove_stale(runs_dir)
    remove_stale(out_dir)
    params = [p.path for p in sweep.params]
    rows = {s.run_id: Row.of(s) for s in sweep.samples}
    result = SweepResult(sweep, out_dir, cost, list(rows.values()))

    if resume:
        for run_id, old in read_manifest(out_dir / "manifest.csv").items():
            row = rows.get(run_id)
            if row is not None and old["status"] == "ok" and (runs_dir / f"{run_id}.csv").is_file():
                row.status, row.error = "ok", None
                row.metrics, row.worker = old["metrics"], old["worker"]
                result.skipped.append(run_id)

    pending = [
        (s.run_id, s.case)
        for s in sweep.samples
        if s.case is not None and rows[s.run_id].status == "pending"
    ]
    fmus: dict[tuple[int, int], dict[str, str]] = {}
    if sweep.engine == "fmi":
        for _, case in pending:
            key = (case.master.n_agents, case.master.profile_points)
            if key not in fmus:
                built = fmus_for(case, fmu_dir)
                fmus[key] = {m: str(Path(p).resolve()) for m, p in built.items()}
    tasks = [
        Task(
            run_id=run_id,
            case=case,
            engine=sweep.engine,
            fmus=fmus.get((case.master.n_agents, case.master.profile_points)),
            out_file=str((runs_dir / f"{run_id}.csv").resolve()),
        )
        for run_id, case in pending
    ]
    manifest = out_dir / "manifest.csv"
    write_manifest(manifest, params, result.rows)
    for r in result.rows:
        if r.status == "failed" and on_run is not None:
            on_run(r)

    if tasks:
        with (
            open_client(scheduler, workers, connect_timeout)
            if client is None
            else _given(client) as c,
            Progress(
                TextColumn("{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TimeElapsedColumn(),
                TimeRemainingColumn(),
                console=console,
                disable=not progress,
            ) as bar,
        ):
            c.register_plugin(Lean(), name=Lean.name)
            if recycle:
                c.register_plugin(Recycler(recycle), name=Recycler.name)
            elif Recycler.name in _worker_plugins(c):
                c.unregister_worker_plugin(Recycler.name)
            token = uuid.uuid4().hex[:8]
            t_runs = time.perf_counter()
            label = f"sweep {escape(sweep.name)}"
            bar_id = bar.add_task(label, total=len(tasks))
            futures = {
                c.submit(task, t, key=f"{KEY_PREFIX}{t.run_id}-{token}", pure=False): t.run_id
                for t in tasks
            }
            n_failed = 0
            for fut in as_completed(futures, timeout=timeout):
                run_id = futures[fut]
                try:
                    outcome = fut.result()
                except (Exception, asyncio.CancelledError) as exc:
                    outcome = _lost(run_id, exc)
                fut.release()
                row = rows[run_id]
                row.record(outcome)
                result.executed.append(outcome)
                write_manifest(manifest, params, result.rows)
                n_failed += row.status != "ok"
                bar.update(
                    bar_id,
                    advance=1,
                    description=label + (f" ([red]{n_failed} failed[/red])" if n_failed else ""),
                )
                if on_run is not None:
                    on_run(row)
            result.run_seconds = time.perf_counter() - t_runs

    result.heatmap = draw_heatmap(sweep, result.rows, cost, out_dir / "heatmap.png")
    write_summary(result)
    result.wall_seconds = time.perf_counter() - t_start
    return result


def _worker_plugins(client: Any) -> set[str]:
    """Names of the worker plugins the scheduler hands to its workers."""

    def names(dask_scheduler) -> list[str]:
        return list(dask_scheduler.worker_plugins)

    return set(client.run_on_scheduler(names))


@contextmanager
def _given(client: Any) -> Iterator[Any]:
    yield client


def describe(row: Row) -> str:
    """`path = value, …` of a row (reals to 4 significant digits)."""
    return ", ".join(f"{k} = {short_value(v)}" for k, v in row.values.items())
