"""`dps-cosim sweep`: sweep files, runs on dask workers (a LocalCluster, and a scheduler and
workers started as separate processes), failures, resume, the manifest and the heat map."""

from __future__ import annotations

import collections
import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import dask
import numpy as np
import psutil
import pytest
from fmpy.util import read_csv
from helpers import PAPER, ROOT

from orchestrator.sweep import SweepError, load_sweep, open_client, read_manifest, run_sweep
from orchestrator.sweep.design import latin_hypercube
from orchestrator.sweep.worker import execute_run

DASK = Path(sys.executable).parent / "dask"
#: No sweep here needs more than a few seconds: a stuck cluster fails the test instead.
TIMEOUT = 120.0


def write_sweep(
    tmp_path: Path,
    parameters: str,
    *,
    head: str = "",
    overrides: str = '"master.stop_time" = 0.5',
    name: str = "s.toml",
) -> Path:
    path = tmp_path / name
    path.write_text(
        f'[sweep]\nscenario = "{PAPER}"\ncase = "mobile"\n{head}\n'
        f"[overrides]\n{overrides}\n[parameters]\n{parameters}\n"
    )
    return path


@pytest.fixture(scope="session")
def fmu_dir(paper_fmus) -> Path:
    return paper_fmus["plant"].parent


@pytest.fixture(scope="module")
def client():
    """A 2-worker LocalCluster shared by the tests that only need some cluster."""
    with open_client(workers=2) as c:
        yield c


def extractions_per_worker(result) -> dict[str, int]:
    counts: dict[str, int] = collections.Counter()
    for o in result.executed:
        counts[o.worker] += o.extractions
    return counts


# --- runs on clusters -------------------------------------------------------------------------


def test_cli_sweep_on_a_local_cluster_of_two_workers(tmp_path, fmu_dir):
    path = write_sweep(
        tmp_path,
        '"agents.law" = ["fixed", "theorem1"]\n'
        '"agents.theta0[1]" = [0.2, 0.3]\n"agents.theta0[2]" = [0.7, 0.8]',
        overrides='"master.stop_time" = 20.0',
    )
    out = tmp_path / "out"
    res = subprocess.run(
        [
            *(sys.executable, "-m", "orchestrator.cli", "sweep", str(path)),
            *("--workers", "2", "--out", str(out), "--fmus", str(fmu_dir)),
            *("--set", "master.stop_time=0.5"),
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stdout + res.stderr
    rows = read_manifest(out / "manifest.csv")
    assert len(rows) == 8 and all(r["status"] == "ok" for r in rows.values())
    # --set won over the file's T = 20 s.
    assert all(r["metrics"]["t_end"] == 0.5 for r in rows.values())
    assert sorted(p.stem for p in (out / "runs").glob("*.csv")) == sorted(rows)
    # Both worker processes ran some of the runs.
    assert len({r["worker"] for r in rows.values()}) == 2
    assert (out / "heatmap.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    best = min(rows, key=lambda k: rows[k]["metrics"]["int_w2"])
    assert f"best (∫‖w‖² dt = {rows[best]['metrics']['int_w2']:.5g}): run {best}" in res.stdout


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(procs: list[subprocess.Popen]) -> None:
    """Workers first (they close quickly while their scheduler is still there), then the rest."""
    for batch in (procs[1:], procs[:1]):
        for p in batch:
            if p.poll() is None:
                p.terminate()
        for p in batch:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=10)


def test_sweep_on_a_scheduler_and_workers_started_as_processes(tmp_path, fmu_dir):
    from distributed import Client

    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    common = {"cwd": tmp_path, "stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    procs = [
        subprocess.Popen(
            [str(DASK), "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
            **common,
        )
    ]
    try:
        for _ in range(2):
            procs.append(
                subprocess.Popen(
                    [str(DASK), "worker", address, "--nthreads", "1", "--no-dashboard"], **common
                )
            )
        deadline = time.monotonic() + 60
        while True:  # the scheduler takes a moment to listen
            try:
                with Client(address, timeout=5) as c:
                    c.wait_for_workers(2, timeout=60)
                break
            except OSError:
                assert time.monotonic() < deadline, "the scheduler never came up"
                time.sleep(0.5)
        path = write_sweep(tmp_path, '"agents.theta0[1]" = [0.15, 0.2, 0.25, 0.3]')
        result = run_sweep(
            load_sweep(path),
            tmp_path / "out",
            timeout=TIMEOUT,
            scheduler=address,
            workers=2,
            fmu_dir=fmu_dir,
            progress=False,
        )
        assert [r.status for r in result.rows] == ["ok"] * 4, [r.error for r in result.rows]
        # The runs ran in the worker processes started here (the nannies' children).
        children = {
            c.pid for p in procs[1:] for c in psutil.Process(p.pid).children(recursive=True)
        }
        pids = {int(o.worker.rsplit(":", 1)[1]) for o in result.executed}
        assert pids <= children and len(pids) == 2
        assert all(n <= 2 for n in extractions_per_worker(result).values())
    finally:
        _stop(procs)


def test_failed_runs_are_recorded_with_their_message_and_the_others_complete(
    tmp_path, fmu_dir, client
):
    # Γ12 = 30 makes Γ indefinite, plant eps = 0.04 disagrees with the agents' 0.035 (both
    # FMUs hold eps) and p = nan is not finite: each is refused when the sample is resolved.
    path = write_sweep(
        tmp_path,
        '"agents.Gamma[1,2]" = [10.0, 30.0]\n"plant.eps" = [0.035, 0.04]\n"agents.p" = [1.0, nan]',
    )
    result = run_sweep(
        load_sweep(path), tmp_path / "out", client=client, fmu_dir=fmu_dir, timeout=TIMEOUT
    )
    by_values = {
        (r.values["agents.Gamma[1,2]"], r.values["plant.eps"], r.values["agents.p"]): r
        for r in result.rows
    }
    good = by_values[(10.0, 0.035, 1.0)]
    assert good.status == "ok" and good.error is None and good.metrics["int_w2"] > 0
    for (g12, eps, p), row in by_values.items():
        if (g12, eps, p) == (10.0, 0.035, 1.0):
            continue
        assert row.status == "failed"
        if not math.isfinite(p):  # p is checked before Γ
            assert row.error.startswith("[agents] p:") and "not finite" in row.error
        elif g12 == 30.0:
            assert "Gamma" in row.error and "positive definite" in row.error
        else:
            assert "eps" in row.error and "0.04" in row.error
    manifest = read_manifest(tmp_path / "out" / "manifest.csv")
    assert {k: v["status"] for k, v in manifest.items()} == {
        r.run_id: r.status for r in result.rows
    }
    assert (
        manifest[by_values[(30.0, 0.035, 1.0)].run_id]["error"]
        == by_values[(30.0, 0.035, 1.0)].error
    )
    # Only the sample that resolved was sent to the workers.
    assert [o.run_id for o in result.executed] == [good.run_id]


def test_a_worker_exception_and_a_dead_worker_are_recorded(tmp_path, fmu_dir):
    path = write_sweep(tmp_path, '"agents.theta0[1]" = [0.1, 0.2, 0.3, 0.4]')
    sweep = load_sweep(path)
    raising, dying = sweep.samples[1].run_id, sweep.samples[2].run_id

    def task(t):
        if t.run_id == raising:
            raise RuntimeError("boom in the worker")
        if t.run_id == dying:
            os._exit(3)
        return execute_run(t)

    # One task per worker at a time, and a task whose worker dies twice is given up.
    with (
        dask.config.set(
            {
                "distributed.scheduler.allowed-failures": 1,
                "distributed.scheduler.worker-saturation": 1.0,
            }
        ),
        open_client(workers=2) as c,
    ):
        result = run_sweep(
            sweep, tmp_path / "out", client=c, fmu_dir=fmu_dir, task=task, timeout=TIMEOUT
        )
    rows = {r.run_id: r for r in result.rows}
    assert rows[raising].status == "failed"
    assert rows[raising].error == "worker exception: RuntimeError: boom in the worker"
    assert rows[dying].status == "failed"
    assert rows[dying].error.startswith("worker exception: KilledWorker")
    assert [r.status for r in result.rows if r.run_id not in (raising, dying)] == ["ok", "ok"]


def test_resume_does_not_redo_finished_runs(tmp_path, fmu_dir, client):
    # max_internal_steps = 1 against two internal steps per step (dt_max = 0.005): a sample
    # that resolves and then fails in its worker, at the plant's first step.
    path = write_sweep(
        tmp_path,
        '"plant.max_internal_steps" = [10000, 1]\n"agents.theta0[1]" = [0.2, 0.3]',
        overrides='"master.stop_time" = 0.5\n"plant.dt_max" = 0.005',
    )
    sweep = load_sweep(path)
    out = tmp_path / "out"
    first = run_sweep(sweep, out, client=client, fmu_dir=fmu_dir, timeout=TIMEOUT)
    ok = [r.run_id for r in first.rows if r.status == "ok"]
    failed = [r.run_id for r in first.rows if r.status == "failed"]
    assert len(ok) == 2 and len(failed) == 2 and len(first.executed) == 4
    mtimes = {k: (out / "runs" / f"{k}.csv").stat().st_mtime_ns for k in ok}

    again = run_sweep(
        load_sweep(path), out, client=client, fmu_dir=fmu_dir, resume=True, timeout=TIMEOUT
    )
    assert sorted(again.skipped) == sorted(ok)
    assert sorted(o.run_id for o in again.executed) == sorted(failed)
    assert {k: (out / "runs" / f"{k}.csv").stat().st_mtime_ns for k in ok} == mtimes
    kept = {r.run_id: r.metrics for r in again.rows if r.run_id in ok}
    assert kept == {r.run_id: r.metrics for r in first.rows if r.run_id in ok}

    # A run whose file is gone is done again, as is every run without --resume.
    (out / "runs" / f"{ok[0]}.csv").unlink()
    third = run_sweep(sweep, out, client=client, fmu_dir=fmu_dir, resume=True, timeout=TIMEOUT)
    assert sorted(o.run_id for o in third.executed) == sorted([ok[0], *failed])
    fresh = run_sweep(sweep, out, client=client, fmu_dir=fmu_dir, timeout=TIMEOUT)
    assert len(fresh.executed) == 4 and not fresh.skipped


def test_manifest_metrics_equal_those_of_the_run_files(tmp_path, fmu_dir, client):
    path = write_sweep(
        tmp_path,
        '"agents.law" = ["fixed", "theorem1"]\n"agents.d" = [0.25, 0.5]',
        overrides='"master.stop_time" = 1.0',
    )
    result = run_sweep(
        load_sweep(path), tmp_path / "out", client=client, fmu_dir=fmu_dir, timeout=TIMEOUT
    )
    assert all(r.status == "ok" for r in result.rows)
    assert all(n <= 2 for n in extractions_per_worker(result).values())
    manifest = read_manifest(tmp_path / "out" / "manifest.csv")
    for run_id, row in manifest.items():
        r = read_csv(tmp_path / "out" / "runs" / f"{run_id}.csv")
        t = r["time"]
        assert len(t) == 101 and t[-1] == pytest.approx(1.0)
        m = row["metrics"]
        assert m["int_w2"] == pytest.approx(np.trapezoid(r["w_norm"] ** 2, t), rel=1e-12)
        assert m["int_u2"] == pytest.approx(
            np.trapezoid(r["u[1]"] ** 2 + r["u[2]"] ** 2, t), rel=1e-12
        )
        assert m["w_norm_end"] == r["w_norm"][-1]
        assert m["t_end"] == t[-1]
    # agents.d means every agent's d; the mobile and fixed runs differ.
    laws = {r.values["agents.law"]: r.metrics["int_w2"] for r in result.rows}
    assert laws["fixed"] != laws["theorem1"]


def test_workers_are_recycled_between_runs_and_extract_each_fmu_once(tmp_path, fmu_dir):
    path = write_sweep(
        tmp_path,
        '"agents.theta0[1]" = [0.1, 0.15, 0.2, 0.25, 0.3, 0.35]\n"agents.law" = ["fixed", "theorem1"]',
    )
    result = run_sweep(
        load_sweep(path), tmp_path / "out", workers=2, recycle=4, fmu_dir=fmu_dir, timeout=TIMEOUT
    )
    assert [r.status for r in result.rows] == ["ok"] * 12, [r.error for r in result.failed]
    runs = collections.Counter(o.worker for o in result.executed)
    # 12 runs, at most 4 per process: at least 3 processes; no run was cut short and redone.
    assert len(result.executed) == 12 and max(runs.values()) <= 4 and len(runs) >= 3, runs
    # Each process extracted each of the two FMUs once, on its first run.
    assert extractions_per_worker(result) == dict.fromkeys(runs, 2)


# --- the sweep file -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("parameters", "head", "expected"),
    [
        ('"agents.p" = [1.0]', "colour = 1", ["'colour'", "[sweep]"]),
        ('"plant.nope" = [1.0]', "", ["'plant.nope'", "no parameter 'nope'"]),
        ('"agents.theta0[3]" = [0.5]', "", ["'agents.theta0[3]'", "n_agents = 2"]),
        ('"agents.Gamma[1,3]" = [1.0]', "", ["'agents.Gamma[1,3]'"]),
        ('"wind.speed" = [1.0]', "", ["'wind.speed'", "plant.<name>"]),
        (
            '"agents.law" = ["fixed", "theorem1"]',
            'design = "lhs"\nsamples = 4',
            ["'agents.law'", "factorial"],
        ),
        ('"agents.p" = [0.5, 2.0]', 'design = "lhs"', ["samples", "lhs"]),
        (
            '"agents.p" = [2.0, 0.5]',
            'design = "lhs"\nsamples = 4',
            ["'agents.p'", "low must be < high"],
        ),
        ('"agents.p" = [0.5]', 'design = "lhs"\nsamples = 4', ["'agents.p'", "[low, high]"]),
        ('"agents.p" = [0.5, 1.0]', 'design = "lhs"\nsamples = 0', ["samples", "1..100000"]),
        ('"agents.p" = [0.5, 1.0]', "samples = 4", ["samples", "only for design = 'lhs'"]),
        ('"agents.p" = [0.5, 1.0]', 'design = "grid"', ["design", "'factorial'"]),
        ('"agents.p" = 1.0', "", ["'agents.p'", "list of values"]),
        ('"agents.p" = ["big"]', "", ["agents.p", "wrong type"]),
        ('"agents.law" = [1]', "", ["agents.law", "wrong type"]),
        ('"agents.p" = [1.0, 1.0]', "", ["'agents.p'", "twice"]),
        ('"agents.d" = [0.1]\n"agents.d[1]" = [0.2]', "", ["'agents.d[1]'", "'agents.d'"]),
        ('"agents.d" = [[0.1, 0.2, 0.3]]', "", ["agents.d", "3 entries"]),
        ('"agents.p" = [1.0]', 'heatmap = ["agents.d"]', ["heatmap", "'agents.d'"]),
        ('"agents.p" = [1.0]', 'engine = "fast"', ["engine", "'fmi'"]),
        ('"agents.p" = [1.0]', 'cost = "energy"', ["cost", "'int_w2'"]),
        ("", "", ["[parameters]", "empty"]),
    ],
)
def test_bad_sweep_files_are_refused_with_the_key(tmp_path, parameters, head, expected):
    path = write_sweep(tmp_path, parameters, head=head)
    with pytest.raises(SweepError) as info:
        load_sweep(path)
    for text in expected:
        assert text in str(info.value), str(info.value)


def test_bad_tables_overrides_cases_and_scenarios_are_refused(tmp_path):
    bad = tmp_path / "top.toml"
    bad.write_text(f'[sweep]\nscenario = "{PAPER}"\ncase = "mobile"\n[grid]\nx = 1\n')
    with pytest.raises(SweepError, match=r"unknown key 'grid' in table \[top level\]"):
        load_sweep(bad)
    p = write_sweep(tmp_path, '"agents.p" = [1.0]', overrides='"plant.tau_max" = 3.0')
    with pytest.raises(SweepError, match=r"\[overrides\] 'plant.tau_max'"):
        load_sweep(p)
    p = write_sweep(tmp_path, '"agents.p" = [1.0]', overrides='"master.stop_time" = "long"')
    with pytest.raises(SweepError, match="stop_time"):
        load_sweep(p)
    p = tmp_path / "case.toml"
    p.write_text(
        f'[sweep]\nscenario = "{PAPER}"\ncase = "nope"\n[parameters]\n"agents.p" = [1.0]\n'
    )
    with pytest.raises(SweepError, match="case: = 'nope' is not a case"):
        load_sweep(p)
    p.write_text('[sweep]\nscenario = "missing.toml"\n[parameters]\n"agents.p" = [1.0]\n')
    with pytest.raises(SweepError, match=r"scenario = 'missing\.toml'"):
        load_sweep(p)
    p.write_text(f'[sweep]\nscenario = "{PAPER}"\n[parameters]\n"agents.p" = [1.0]\n')
    with pytest.raises(SweepError, match="case: is required"):
        load_sweep(p)


def test_cli_refuses_a_bad_sweep_file_with_exit_2(tmp_path):
    path = write_sweep(tmp_path, '"plant.nope" = [1.0]')
    res = subprocess.run(
        [sys.executable, "-m", "orchestrator.cli", "sweep", str(path)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 2
    assert "sweep refused" in res.stderr and "plant.nope" in res.stderr


def test_cli_exits_1_when_a_run_failed(tmp_path):
    # Both samples are refused when resolved, so no cluster is even started.
    path = write_sweep(tmp_path, '"agents.Gamma[1,2]" = [30.0, 40.0]')
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "orchestrator.cli",
            "sweep",
            str(path),
            "--out",
            str(tmp_path / "o"),
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 1, res.stdout + res.stderr
    assert res.stdout.count("failed (agents.Gamma[1,2] = ") == 2
    assert "positive definite" in res.stdout and "no run succeeded" in res.stdout
    rows = read_manifest(tmp_path / "o" / "manifest.csv")
    assert [r["status"] for r in rows.values()] == ["failed", "failed"]


# --- designs ----------------------------------------------------------------------------------


def test_latin_hypercube_fills_each_stratum_once_and_is_seeded(tmp_path):
    u = latin_hypercube(10, 3, seed=7)
    for d in range(3):
        assert sorted(np.floor(u[:, d] * 10).astype(int)) == list(range(10))
    assert np.array_equal(u, latin_hypercube(10, 3, seed=7))
    assert not np.array_equal(u, latin_hypercube(10, 3, seed=8))

    head = 'design = "lhs"\nsamples = 10\nseed = 3'
    params = '"agents.p" = [0.5, 2.0]\n"plant.n_cells" = [100, 400]\n"agents.d" = [0.1, 1.0]'
    sweep = load_sweep(write_sweep(tmp_path, params, head=head))
    assert len(sweep.samples) == 10 and all(s.case is not None for s in sweep.samples)
    p = [s.values["agents.p"] for s in sweep.samples]
    assert sorted(int((v - 0.5) / 1.5 * 10) for v in p) == list(range(10))
    cells = [s.values["plant.n_cells"] for s in sweep.samples]
    assert all(isinstance(c, int) and 100 <= c <= 400 for c in cells)
    assert [s.case.plant["n_cells"] for s in sweep.samples] == cells
    d = sweep.samples[0].values["agents.d"]
    assert sweep.samples[0].case.agents["d[1]"] == sweep.samples[0].case.agents["d[2]"] == d
    again = load_sweep(write_sweep(tmp_path, params, head=head, name="t.toml"))
    assert [s.values for s in again.samples] == [s.values for s in sweep.samples]
    other = load_sweep(write_sweep(tmp_path, params, head=head.replace("3", "4"), name="u.toml"))
    assert [s.values for s in other.samples] != [s.values for s in sweep.samples]


def test_factorial_samples_resolve_to_cases_with_deterministic_run_ids(tmp_path):
    params = (
        '"agents.law" = ["fixed", "theorem1"]\n"agents.Gamma[1,2]" = [5.0, 10.0]\n'
        '"plant.tau" = [1.0, 2.0]'
    )
    sweep = load_sweep(write_sweep(tmp_path, params))
    assert len(sweep.samples) == 8
    s = sweep.samples[3]  # fixed, Γ12 = 10, τ = 2 (the last parameter varies fastest)
    assert s.values == {"agents.law": "fixed", "agents.Gamma[1,2]": 10.0, "plant.tau": 2.0}
    assert s.case.agents["Gamma[1,2]"] == s.case.agents["Gamma[2,1]"] == 10.0
    assert s.case.agents["law"] == "fixed" and s.case.plant["tau"] == 2.0
    assert s.case.master.stop_time == 0.5
    ids = [x.run_id for x in sweep.samples]
    assert len(set(ids)) == 8 and ids[3].startswith("0003-")
    assert [
        x.run_id for x in load_sweep(write_sweep(tmp_path, params, name="t.toml")).samples
    ] == ids
    longer = load_sweep(
        write_sweep(tmp_path, params, overrides='"master.stop_time" = 1.0', name="u.toml")
    )
    assert not set(x.run_id for x in longer.samples) & set(ids)
    # The nested spelling of the same file is the same sweep.
    nested = tmp_path / "n.toml"
    nested.write_text(
        f'[sweep]\nscenario = "{PAPER}"\ncase = "mobile"\n[overrides.master]\nstop_time = 0.5\n'
        '[parameters.agents]\nlaw = ["fixed", "theorem1"]\n"Gamma[1,2]" = [5.0, 10.0]\n'
        "[parameters.plant]\ntau = [1.0, 2.0]\n"
    )
    assert [x.run_id for x in load_sweep(nested).samples] == ids


def test_shipped_studies_load():
    placement = load_sweep(ROOT / "sweeps" / "placement.toml")
    assert len(placement.samples) == 32 and placement.engine == "fmi"
    assert {s.case.master.stop_time for s in placement.samples} == {20.0}
    assert {s.case.agents["law"] for s in placement.samples} == {"fixed", "theorem1"}
    gains = load_sweep(ROOT / "sweeps" / "gains.toml")
    assert gains.design == "lhs" and all(s.case is not None for s in gains.samples)
    assert {p.path for p in gains.params} == {"agents.p", "agents.d"}


def test_overrides_apply_to_every_run_and_the_callers_win_where_they_overlap(tmp_path):
    path = write_sweep(
        tmp_path,
        '"agents.p" = [1.0, 2.0]',
        overrides='"agents.theta0" = [0.3, 0.7]\n"master.stop_time" = 1.0\n"plant.tau" = 1.5',
    )
    sweep = load_sweep(path, {"agents.theta0[1]": 0.25, "master.stop_time": 2.0})
    for s in sweep.samples:
        assert s.case.agents["theta0[1]"] == 0.25 and s.case.agents["theta0[2]"] == 0.7
        assert s.case.master.stop_time == 2.0 and s.case.plant["tau"] == 1.5
    assert [s.case.agents["p"] for s in sweep.samples] == [1.0, 2.0]
    with pytest.raises(SweepError, match=r"\[--set\] 'plant.nope'"):
        load_sweep(path, {"plant.nope": 1.0})


def test_an_override_of_a_swept_parameter_is_refused(tmp_path):
    path = write_sweep(tmp_path, '"agents.law" = ["fixed", "theorem1"]\n"agents.theta0[1]" = [0.2]')
    with pytest.raises(SweepError, match=r"\[--set\] 'agents.law': is swept"):
        load_sweep(path, {"agents.law": "off"})
    bad = write_sweep(
        tmp_path, '"agents.d" = [0.1]', overrides='"agents.d[2]" = 0.3', name="t.toml"
    )
    with pytest.raises(SweepError, match=r"\[overrides\] 'agents.d\[2\]': is swept"):
        load_sweep(bad)
    # Setting all agents' θ0 and sweeping agent 1's leaves agent 2's from the override.
    sweep = load_sweep(path, {"agents.theta0": [0.3, 0.7]})
    assert {s.case.agents["theta0[2]"] for s in sweep.samples} == {0.7}
