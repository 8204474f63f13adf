"""`make fuzz` in `make test`: a 100-trial smoke run per FMU against the FMUs as built, and
the supervisor catching a crash, an exit and a hang (the self-test kinds) as missed targets."""

from __future__ import annotations

import re
import subprocess
import sys
import time

import pytest

from fuzz.cli import table
from fuzz.kinds import KINDS
from fuzz.supervisor import ROOT

#: The smoke run must stay quick: it runs in every `make test`.
SMOKE_SECONDS = 60.0


def _fuzz(fmus, *args: str, timeout: float = 300.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "fuzz", "--fmus", str(fmus), *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=timeout,
        check=False,
    )


def _rows(stdout: str) -> dict[tuple[str, str], dict[str, int]]:
    """The summary table: (FMU, kind) → counts by column."""
    lines = stdout.splitlines()
    k = next(i for i, line in enumerate(lines) if line.startswith("FMU "))
    head = re.split(r"\s{2,}", lines[k].strip())
    rows = {}
    for line in lines[k + 2 :]:
        if not line.strip():
            break
        cells = re.split(r"\s{2,}", line.strip())
        rows[cells[0], cells[1]] = {h: int(c) for h, c in zip(head[2:-1], cells[2:-1], strict=True)}
    return rows


def test_a_100_trial_smoke_run_meets_every_target(paper_fmus):
    t0 = time.perf_counter()
    res = _fuzz(paper_fmus["plant"].parent, "--trials", "100", "--seed", "1", "--timeout", "30")
    seconds = time.perf_counter() - t0
    print(res.stdout)
    assert res.returncode == 0, res.stdout[-6000:] + res.stderr[-3000:]
    met = "targets (all 0): violation 0, mismatch 0, non-finite 0, fatal 0, hang 0, crash 0: met"
    assert met in res.stdout
    rows = _rows(res.stdout)
    for fmu in ("plant", "agents"):
        # counts by trial kind and outcome: every kind has its row, the shares are equal
        for kind in KINDS:
            counts = rows[fmu, kind]
            assert counts["trials"] in (100 // len(KINDS), -(-100 // len(KINDS))), (fmu, kind)
            assert counts["ok"] + counts["refused"] == counts["trials"], (fmu, kind)
        assert rows[fmu, "all"]["trials"] == 100
        # the trials reach both outcomes: the bad values are refused, the valid ones accepted
        assert rows[fmu, "all"]["ok"] > 0 and rows[fmu, "all"]["refused"] > 0
    assert rows["all", "all"]["trials"] == 200
    assert seconds < SMOKE_SECONDS, f"the smoke run took {seconds:.0f} s"


def test_a_crash_an_exit_and_a_hang_are_caught_and_the_worker_replaced(paper_fmus):
    res = _fuzz(
        paper_fmus["plant"].parent,
        "--trials",
        "3",
        "--kinds",
        "selftest_crash,selftest_exit,selftest_hang",
        "--workers",
        "1",
        "--timeout",
        "3",
    )
    assert res.returncode == 1, res.stdout + res.stderr
    rows = _rows(res.stdout)
    for fmu in ("plant", "agents"):
        assert rows[fmu, "selftest_crash"]["crash"] == 1
        assert rows[fmu, "selftest_exit"]["crash"] == 1
        assert rows[fmu, "selftest_hang"]["hang"] == 1
    assert "killed by SIGSEGV" in res.stdout and "exited with status 3" in res.stdout
    assert "no result after 3 s" in res.stdout
    assert "6 workers replaced" in res.stdout
    assert "crash 4" in res.stdout and "hang 2" in res.stdout and ": MISSED" in res.stdout
    # each failed trial says how to replay it
    assert res.stdout.count("--replay plant:selftest_") == 3


@pytest.mark.parametrize("outcome", ["nonfinite", "mismatch", "fatal"])
def test_the_summary_counts_each_outcome_in_its_column(outcome):
    results = [
        {"fmu": "plant", "kind": "state", "outcome": "ok", "seconds": 0.1},
        {"fmu": "plant", "kind": "state", "outcome": outcome, "seconds": 0.3},
        {"fmu": "plant", "kind": "input", "outcome": "refused", "seconds": 0.2},
    ]
    rows = _rows(table(results) + "\n")
    title = {"nonfinite": "non-finite"}.get(outcome, outcome)
    assert rows["plant", "state"]["trials"] == 2
    assert rows["plant", "state"]["ok"] == 1 and rows["plant", "state"][title] == 1
    assert rows["plant", "input"]["refused"] == 1 and rows["plant", "input"][title] == 0
    assert rows["all", "all"] == {**rows["plant", "all"]}
    assert rows["all", "all"]["trials"] == 3 and rows["all", "all"][title] == 1
