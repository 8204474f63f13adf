"""valgrind over the FMU runtime: 0 invalid reads, writes and frees (pythonfmu's binary had one
use-after-free per loaded copy at every exit).

Two hosts, each under memcheck with PYTHONMALLOC=malloc (so that every Python allocation is a
malloc valgrind tracks; pymalloc's address_in_range would read outside its blocks on purpose):

- the project's C host (tests/chost/fmi_host.c) running both FMUs for a few steps, with no
  Python in the process but the FMUs' own;
- an fmpy process that instantiates, steps and frees each FMU CYCLES times (100 by default,
  $DPS_VALGRIND_CYCLES to change it), each time from a fresh extraction (made beforehand, so
  that the valgrind time goes to the FMU), and then exits normally.

--undef-value-errors=no: CPython 3.11 itself reports uses of the unset spare digit of the small
ints _PyLong_New makes (the origin of every such report here). They are neither memory-safety
errors nor the runtime's, and valgrind would turn them into the exit code. tests/fmus/common/gateway/
valgrind.supp suppresses one ld.so false positive (explained there). -s prints what was used.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shutil
import subprocess
import sys
import zipfile
from typing import TYPE_CHECKING

import pytest
from gwtools import C_HOST_ENV, DRIVER, ROOT, compile_c_host
from test_c_host import write_plan

from orchestrator.config.scenario import load_scenario

if TYPE_CHECKING:
    from pathlib import Path

SUPPRESSIONS = ROOT / "tests" / "fmus" / "common" / "gateway" / "valgrind.supp"
CYCLES = int(os.environ.get("DPS_VALGRIND_CYCLES", "100"))
INVALID = re.compile(r"== (Invalid (read|write) of size|Invalid free\(\)|Mismatched free\(\))")


def _valgrind() -> str:
    path = shutil.which("valgrind")
    if path is None:
        pytest.fail("valgrind is needed (make sysdeps installs it)")
    return path


def _memcheck(log: Path) -> list[str]:
    return [
        _valgrind(),
        "--error-exitcode=97",
        "-s",
        "--undef-value-errors=no",
        f"--suppressions={SUPPRESSIONS}",
        "--num-callers=30",
        f"--log-file={log}",
    ]


def _check(log: Path, returncode: int, what: str) -> None:
    text = log.read_text(errors="replace")
    summaries = sorted(set(re.findall(r"ERROR SUMMARY: .*", text)))
    print(f"{what}: {' | '.join(summaries)}")
    for line in re.findall(r"used_suppression: .*", text):
        print(f"{what}: {line}")
    invalid = INVALID.findall(text)
    assert not invalid, f"{what}: {len(invalid)} invalid accesses\n{text[-6000:]}"
    assert summaries, text[-6000:]
    assert all(s.startswith("ERROR SUMMARY: 0 errors from 0 contexts") for s in summaries), text[
        -6000:
    ]
    assert returncode == 0, f"{what}: exit {returncode}\n{text[-6000:]}"


def test_the_c_host_runs_both_fmus_without_invalid_accesses(paper_fmus, tmp_path):
    host = compile_c_host(ROOT / "tests" / "chost" / "fmi_host.c", tmp_path / "fmi_host")
    case = load_scenario(ROOT / "scenarios" / "paper.toml").case("mobile")
    case = dataclasses.replace(
        case, master=dataclasses.replace(case.master, stop_time=0.05, interpolate=False)
    )
    plan = write_plan(case, paper_fmus, tmp_path, 0.05, case.master.step)
    log = tmp_path / "valgrind.log"
    env = {**C_HOST_ENV, "PYTHONMALLOC": "malloc"}
    res = subprocess.run(
        [*_memcheck(log), str(host), str(plan)],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert "5 steps done" in res.stdout, res.stdout + res.stderr[-3000:]
    _check(log, res.returncode, "C host, plant + agents")


def test_fmpy_instantiates_steps_and_frees_each_fmu_from_fresh_extractions(paper_fmus, tmp_path):
    runs = []
    for model in ("plant", "agents"):
        fmu = str(paper_fmus[model])
        copies = []
        for k in range(CYCLES + 1):  # one more for the warm-up
            folder = tmp_path / f"{model}{k}"
            with zipfile.ZipFile(fmu) as z:
                z.extractall(folder)
            copies.append(str(folder))
        spec = {
            "fmus": [fmu],
            "copies": {fmu: copies},
            "n": CYCLES,
            "warmup": 1,
            "steps": 3,
            "fresh": True,
            "freeze": True,
        }
        log = tmp_path / f"valgrind-{model}.log"
        env = {**os.environ, "PYTHONMALLOC": "malloc"}
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
        command = [*_memcheck(log), sys.executable, str(DRIVER), "cycles", json.dumps(spec)]
        # The two processes run side by side: each spends half a minute starting Python.
        runs.append(
            (model, log, subprocess.Popen(command, env=env, stdout=subprocess.PIPE, text=True))
        )
    for model, log, process in runs:
        stdout, _ = process.communicate(timeout=900)
        report = json.loads(stdout.strip().splitlines()[-1])
        assert report["cycles"] == CYCLES and report["instances"] == 0, report
        _check(log, process.returncode, f"fmpy, {model}, {CYCLES} fresh extractions")
