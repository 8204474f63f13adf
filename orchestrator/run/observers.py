"""Observers of an execution: the recorder (results in memory, CSV written atomically) and the
progress bar."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np
from fmpy.util import write_csv
from rich.progress import BarColumn, Progress, TaskID, TextColumn, TimeRemainingColumn

from orchestrator.files import atomic_path

if TYPE_CHECKING:
    from pathlib import Path

    from orchestrator.errors import CoSimError
    from orchestrator.run.master import Execution


class Recorder:
    """Records the chosen variables at t0 and after every `every`-th step."""

    def __init__(self, variables: dict[str, tuple[str, ...]], every: int = 1) -> None:
        self.variables = variables
        self.every = every
        self.times: list[float] = []
        self.rows: list[np.ndarray] = []

    @property
    def columns(self) -> list[str]:
        """Recorded names, in column order."""
        return [name for names in self.variables.values() for name in names]

    def _sample(self, execution: Execution, k: int) -> None:
        self.times.append(execution.now)
        self.rows.append(
            np.concatenate(
                [execution.read(slave, names) for slave, names in self.variables.items()]
            )
        )

    def started(self, execution: Execution) -> None:
        self._sample(execution, 0)

    def stepped(self, execution: Execution, k: int) -> None:
        if k % self.every == 0:
            self._sample(execution, k)

    def finished(self, execution: Execution, error: CoSimError | None) -> None:
        pass

    def result(self) -> np.ndarray:
        """The records as a structured array: `time`, then one field per recorded variable."""
        dtype = [("time", np.float64)] + [(c, np.float64) for c in self.columns]
        out = np.zeros(len(self.times), dtype=dtype)
        if self.times:
            out["time"] = self.times
            data = np.vstack(self.rows)
            for j, c in enumerate(self.columns):
                out[c] = data[:, j]
        return out


def write_results_csv(path: Path, result: np.ndarray) -> None:
    """Write as fmpy's write_csv does, atomically (temporary name, then rename)."""
    with atomic_path(path) as tmp:
        write_csv(str(tmp), result)


class ProgressBar:
    """A progress bar that appears only once a run has taken longer than `delay` seconds."""

    def __init__(self, label: str, delay: float = 1.0, enabled: bool = True) -> None:
        self.label = label
        self.delay = delay
        self.enabled = enabled
        self._t0 = 0.0
        self._progress: Progress | None = None
        self._task: TaskID | None = None
        self.shown = False

    def started(self, execution: Execution) -> None:
        self._t0 = time.perf_counter()

    def stepped(self, execution: Execution, k: int) -> None:
        if not self.enabled:
            return
        if self._progress is None and time.perf_counter() - self._t0 > self.delay:
            self._progress = Progress(
                TextColumn("{task.description}"),
                BarColumn(),
                TextColumn("t = {task.fields[t]:.2f} s{task.fields[steps]}"),
                TimeRemainingColumn(),
                transient=True,
            )
            self._progress.start()
            self._task = self._progress.add_task(
                self.label, total=execution.stop_time - execution.start_time, t=0.0, steps=""
            )
            self.shown = True
        if self._progress is not None and self._task is not None and k % 20 == 0:
            control = execution.control
            steps = "" if control is None else f"  {control.stats.describe()}"
            self._progress.update(
                self._task,
                completed=execution.now - execution.start_time,
                t=execution.now,
                steps=steps,
            )

    def finished(self, execution: Execution, error: CoSimError | None) -> None:
        if self._progress is not None:
            self._progress.stop()
            self._progress = None
