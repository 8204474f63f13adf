"""The supervisor: deals trials to worker processes, with a watchdog on each trial.

Each worker slot is a thread that owns one worker process at a time. It sends a trial, then
waits at most `watchdog` seconds for its result. A worker that dies (a signal or an exit) is a
crash of that trial, one that does not answer in time is a hang (it is killed); either way the
trial is recorded with its seed and the tail of the worker's stderr (faulthandler's stack), and
the slot starts a fresh worker for the next trial.
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import select
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO

if TYPE_CHECKING:
    from collections.abc import Callable

ROOT = Path(__file__).resolve().parents[1]
#: How long a fresh worker may take to import fmpy and extract the FMUs.
STARTUP_SECONDS = 120.0


@dataclass(frozen=True)
class Spec:
    """One trial: the FMU, the kind, its ordinal among that FMU's trials of the kind, a seed."""

    fmu: str
    kind: str
    ordinal: int
    seed: int
    #: record every FMI call of the trial (--trace)
    trace: bool = False

    @property
    def token(self) -> str:
        """What --replay takes."""
        return f"{self.fmu}:{self.kind}:{self.ordinal}:{self.seed}"

    @classmethod
    def parse(cls, token: str, trace: bool = False) -> Spec:
        fmu, kind, ordinal, seed = token.split(":")
        return cls(fmu, kind, int(ordinal), int(seed), trace)

    def as_dict(self) -> dict[str, Any]:
        spec = {"fmu": self.fmu, "kind": self.kind, "ordinal": self.ordinal, "seed": self.seed}
        return {**spec, "trace": True} if self.trace else spec


class WorkerDied(Exception):  # noqa: N818 (an event, not an error of ours)
    """The worker process ended."""


class Worker:
    """One worker process and its result pipe."""

    def __init__(self, catalogue: Path, watchdog: float, workdir: Path, log: Path) -> None:
        read_fd, write_fd = os.pipe()
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
        env.setdefault("PYTHONFAULTHANDLER", "1")
        self.log = log
        self.errors = log.open("ab")
        workdir.mkdir(parents=True, exist_ok=True)
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "fuzz.worker",
                str(catalogue),
                str(write_fd),
                str(watchdog),
                str(workdir),
            ],
            stdin=subprocess.PIPE,
            stdout=self.errors,
            stderr=self.errors,
            pass_fds=(write_fd,),
            start_new_session=True,
            cwd=workdir,
            env=env,
        )
        os.close(write_fd)
        self.results: BinaryIO = os.fdopen(read_fd, "rb", buffering=0)
        self.buffer = b""
        ready = self.read(STARTUP_SECONDS)
        if ready is None or "ready" not in json.loads(ready):
            self.kill()
            raise RuntimeError(f"a fuzz worker did not start; its output:\n{self.tail(0)}")

    def read(self, timeout: float) -> bytes | None:
        """The next line of results, None after `timeout` s; WorkerDied at end of file."""
        deadline = time.monotonic() + timeout
        while b"\n" not in self.buffer:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            ready, _, _ = select.select([self.results], [], [], left)
            if not ready:
                continue
            chunk = self.results.read(65536)
            if not chunk:
                raise WorkerDied
            self.buffer += chunk
        line, _, self.buffer = self.buffer.partition(b"\n")
        return line

    def send(self, spec: Spec) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write((json.dumps(spec.as_dict()) + "\n").encode())
        self.proc.stdin.flush()

    def offset(self) -> int:
        self.errors.flush()
        return self.log.stat().st_size

    def tail(self, since: int, lines: int = 40) -> str:
        self.errors.flush()
        with self.log.open("rb") as fh:
            fh.seek(since)
            text = fh.read().decode("utf-8", "replace")
        return "\n".join(text.splitlines()[-lines:])

    def kill(self) -> None:
        """End this worker (and anything it started), by its process group."""
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait()
        self.close()

    def stop(self) -> None:
        """Let the worker finish: end of its input, then a grace period."""
        try:
            assert self.proc.stdin is not None
            self.proc.stdin.close()
        except OSError:
            pass
        try:
            self.proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.kill()
        self.close()

    def close(self) -> None:
        for f in (self.results, self.errors, self.proc.stdin):
            try:
                if f is not None:
                    f.close()
            except OSError:
                pass


def _died(proc: subprocess.Popen[bytes]) -> str:
    rc = proc.wait()
    if rc < 0:
        try:
            return f"killed by {signal.Signals(-rc).name}"
        except ValueError:
            return f"killed by signal {-rc}"
    return f"exited with status {rc}"


def run(
    specs: list[Spec],
    catalogue: Path,
    workdir: Path,
    workers: int = 2,
    watchdog: float = 30.0,
    on_result: Callable[[dict[str, Any]], None] | None = None,
) -> tuple[list[dict[str, Any]], int]:
    """Run every trial: the results in the order of `specs`, and how many workers were
    replaced after a crash or a hang."""
    todo: queue.Queue[tuple[int, Spec]] = queue.Queue()
    for item in enumerate(specs):
        todo.put(item)
    results: list[dict[str, Any] | None] = [None] * len(specs)
    lock = threading.Lock()
    failures: list[BaseException] = []
    restarts = [0]

    def record(k: int, result: dict[str, Any]) -> None:
        with lock:
            results[k] = result
            if on_result is not None:
                on_result(result)

    def slot(number: int) -> None:
        worker: Worker | None = None
        spawned = 0
        try:
            while True:
                try:
                    k, spec = todo.get_nowait()
                except queue.Empty:
                    break
                if worker is None:
                    spawned += 1
                    worker = Worker(
                        catalogue,
                        watchdog,
                        workdir / f"w{number}-{spawned}",
                        workdir / f"w{number}-{spawned}.log",
                    )
                mark = worker.offset()
                t0 = time.perf_counter()
                worker.send(spec)
                try:
                    line = worker.read(watchdog)
                except WorkerDied:
                    how = _died(worker.proc)
                    record(k, _lost(spec, "crash", f"the worker {how}", worker.tail(mark), t0))
                    worker.close()
                    worker = None
                    with lock:
                        restarts[0] += 1
                    continue
                if line is None:
                    tail = worker.tail(mark)
                    worker.kill()
                    worker = None
                    with lock:
                        restarts[0] += 1
                    record(k, _lost(spec, "hang", f"no result after {watchdog:g} s", tail, t0))
                    continue
                record(k, json.loads(line))
        except BaseException as exc:
            failures.append(exc)
        finally:
            if worker is not None:
                worker.stop()

    threads = [
        threading.Thread(target=slot, args=(n + 1,), daemon=True) for n in range(max(1, workers))
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if failures:
        raise failures[0]
    done = [r for r in results if r is not None]
    assert len(done) == len(specs)
    return done, restarts[0]


def _lost(spec: Spec, outcome: str, why: str, tail: str, t0: float) -> dict[str, Any]:
    return {
        **spec.as_dict(),
        "outcome": outcome,
        "findings": [f"{outcome}: {why}; the worker's last output:\n{tail}"],
        "calls": 0,
        "errors": 0,
        "seconds": round(time.perf_counter() - t0, 4),
    }
