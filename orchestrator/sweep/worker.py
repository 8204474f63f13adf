"""The worker side of a sweep: one run per task, the FMUs extracted once per process.

A task carries FMU *paths*, never FMU objects. Each worker process extracts each FMU the first
time it needs it and keeps the folder for the rest of its life (keyed by path and mtime, so a
rebuilt FMU is extracted again): the seconds of unzipping and loading are paid once.
"""

from __future__ import annotations

import asyncio
import os
import socket
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from distributed import WorkerPlugin

from orchestrator.fmu.extract import extracted
from orchestrator.run.observers import write_results_csv
from orchestrator.run.runner import run_case, value_at

if TYPE_CHECKING:
    from orchestrator.config.scenario import Case

#: Task keys of sweep runs start with this (the recycler counts only these).
KEY_PREFIX = "dps-run-"


@dataclass(frozen=True)
class Task:
    """What a worker needs for one run; every path absolute (workers share the filesystem)."""

    run_id: str
    case: Case
    engine: str
    fmus: dict[str, str] | None
    out_file: str


@dataclass(frozen=True)
class Outcome:
    """What a worker reports of one run (the records themselves are in `out_file`)."""

    run_id: str
    status: str
    error: str | None
    w_norm_end: float
    int_w2: float
    int_u2: float
    t_end: float
    wall_seconds: float
    worker: str
    #: FMU extractions this task made: 0 once the process has both FMUs extracted.
    extractions: int


def warm_up(fmus: dict[str, str] | None) -> str:
    """Import the run's code and extract the FMUs ahead of the first task; returns the worker."""
    for p in (fmus or {}).values():
        extracted(p)
    return worker_name()


def worker_name() -> str:
    """host:pid of this process."""
    return f"{socket.gethostname()}:{os.getpid()}"


def execute_run(task: Task) -> Outcome:
    """Run one sample through `run_case`, write DIR/runs/<id>.csv, return its metrics.

    Never raises: an FMU error, a bad value the FMUs refuse or an exception of our own becomes
    a failed outcome with its message (what was recorded up to a failure is still written).
    """
    from orchestrator.report.summary import CaseMetrics

    t0 = time.perf_counter()
    nan = float("nan")
    made = 0
    try:
        fmus = {m: Path(p) for m, p in task.fmus.items()} if task.fmus else None
        unzip = None
        if task.engine == "fmi" and fmus:
            unzip = {}
            for model, p in fmus.items():
                unzip[model], fresh = extracted(p)
                made += fresh
        run = run_case(task.case, task.engine, fmus, unzip_dirs=unzip)
        write_results_csv(Path(task.out_file), run.result)
        m = CaseMetrics.of(run)
        return Outcome(
            run_id=task.run_id,
            status=m.status,
            error=m.error,
            w_norm_end=value_at(run.result, "w_norm", task.case.master.stop_time),
            int_w2=m.int_w2,
            int_u2=m.int_u2,
            t_end=m.t_end,
            wall_seconds=run.wall_seconds,
            worker=worker_name(),
            extractions=made,
        )
    except Exception as exc:
        return Outcome(
            run_id=task.run_id,
            status="failed",
            error=f"{type(exc).__name__}: {exc}",
            w_norm_end=nan,
            int_w2=nan,
            int_u2=nan,
            t_end=nan,
            wall_seconds=time.perf_counter() - t0,
            worker=worker_name(),
            extractions=made,
        )


#: Periodic callbacks a sweep worker runs less often than dask's defaults, in ms; as the
#: LocalCluster's config (run.QUIET_CONFIG) says, for workers started elsewhere too.
SLOWER_CALLBACKS = {"tick": 1000, "memory_monitor": 1000, "monitor": 2000}


class Lean(WorkerPlugin):
    """Keep the worker's own threads off the runs' GIL.

    The statistical profiler samples the running thread's stack every 10 ms (it only feeds
    the dashboard, not installed here) and the event loop wakes every 20 ms (tick), 100 ms
    (memory) and 500 ms (system monitor); each wake-up takes the GIL from the run, whose
    pythonfmu calls release and retake it at every FMI call. Measured on the placement sweep:
    runs about 15–20 % slower with the defaults than in a plain process. The profiler is
    stopped and those callbacks slowed down.
    """

    name = "dps-sweep-lean"

    def setup(self, worker) -> None:
        for key in ("profile", "profile-cycle"):
            callback = worker.periodic_callbacks.pop(key, None)
            if callback is not None:
                callback.stop()
        for key, ms in SLOWER_CALLBACKS.items():
            callback = worker.periodic_callbacks.get(key)
            if callback is not None and callback.callback_time < ms:
                callback.callback_time = ms


class Recycler(WorkerPlugin):
    """Restart the worker process after `runs` sweep runs, between two runs, never during one.

    When the last counted run starts the worker pauses (it starts no further task); once that
    run has ended and the client has collected its results the scheduler retires the worker
    and its nanny starts a fresh process, which gets a fresh plugin and FMU cache. Tasks
    queued on it but not started go to other workers; no run is cut short or done twice.
    A worker without a nanny (`dask worker --no-nanny`) is never recycled, since it would not
    come back.

    (The Nanny's own `lifetime` was not used: it is measured in time and retires a worker
    with a run in flight, which is then done again elsewhere; a run longer than the lifetime
    would never finish.)
    """

    name = "dps-sweep-recycler"

    def __init__(self, runs: int, drain_timeout: float = 600.0) -> None:
        self.runs = runs
        self.drain_timeout = drain_timeout
        self.done = 0
        self.worker: Any = None  # the dask Worker, from setup()
        self.recycling = False

    def setup(self, worker) -> None:
        self.worker, self.done, self.recycling = worker, 0, False

    def transition(self, key, start, finish, **kwargs) -> None:
        # Counted as runs start: the pause then takes effect while the last run is under way,
        # before the worker could start a task queued behind it.
        if finish != "executing" or not str(key).startswith(KEY_PREFIX):
            return
        self.done += 1
        if self.done >= self.runs and not self.recycling and self.worker.nanny:
            self.recycling = True
            self.worker.loop.add_callback(self._recycle)

    def _busy(self) -> bool:
        w = self.worker
        return bool(w.state.executing_count) or any(
            str(k).startswith(KEY_PREFIX) for k in list(w.data)
        )

    async def _recycle(self) -> None:
        from distributed.core import Status

        w = self.worker
        if w.status != Status.running:
            return
        # Pause (no new task starts) and keep the memory monitor from resuming the worker.
        w.memory_manager.memory_pause_fraction = False
        w.status = Status.paused
        deadline = time.monotonic() + self.drain_timeout
        while self._busy() and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        # As Worker.close_gracefully does: the scheduler takes the worker out (tasks queued on
        # it go elsewhere, with no failure counted); then the nanny replaces the process
        # (which, unlike the worker closing itself, it expects).
        await w.scheduler.retire_workers(
            workers=[w.address],
            close_workers=False,
            remove=True,
            stimulus_id=f"dps-sweep-recycle-{time.time()}",
        )
        try:
            async with w.rpc(w.nanny) as nanny:
                await nanny.restart(reason="dps-sweep-recycle")
        except OSError:  # CommClosedError: the nanny stopped this process mid-call
            pass
