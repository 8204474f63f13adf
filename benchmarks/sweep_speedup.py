"""The placement sweep (32 runs, FMI engine) serially in-process and on a 2-worker LocalCluster.

The same sweep file, `sweeps/placement.toml` (fixed against mobile agents over a 4 × 4 grid
of initial positions), with T shortened to a few seconds, run in one process of this script:

  - serial: an in-process loop over the samples, each one `run_case` through the FMI master
    and its results file, exactly what a worker does per task (`sweep.worker.execute_run`:
    the FMUs extracted once for the process, the CSV written, the metrics computed);
  - parallel: `run_sweep` on a LocalCluster of 2 single-threaded worker processes, started
    (and each worker's FMUs extracted) before the clock starts; the timing covers the whole
    call: building the tasks, the runs, the manifest after every run and the heat map.

It prints both wall times, the speed-up and whether the two gave the same metrics.
Usage: .venv/bin/python benchmarks/sweep_speedup.py [--stop-time 5] [--workers 2]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from orchestrator.run.runner import fmus_for
from orchestrator.sweep import load_sweep, open_client, run_sweep
from orchestrator.sweep.worker import Task, execute_run, extracted, warm_up

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop-time", type=float, default=5.0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--fmus", type=Path, default=ROOT / "build" / "fmus")
    args = parser.parse_args()
    sweep = load_sweep(ROOT / "sweeps" / "placement.toml", {"master.stop_time": args.stop_time})
    cases = [s.case for s in sweep.samples]
    fmus = {m: str(p.resolve()) for m, p in fmus_for(cases[0], args.fmus).items()}
    print(
        f"sweep {sweep.name}: {len(cases)} runs ({sweep.engine} engine), T = {args.stop_time:g} s, "
        f"h = {cases[0].master.step} s; {os.cpu_count()} cores"
    )
    with tempfile.TemporaryDirectory(prefix="dps_sweep_bench_") as tmp:
        out = Path(tmp)

        for p in fmus.values():  # the same once-per-process extraction as a worker's
            extracted(p)
        t0 = time.perf_counter()
        serial = [
            execute_run(
                Task(s.run_id, s.case, "fmi", fmus, str(out / "serial" / f"{s.run_id}.csv"))
            )
            for s in sweep.samples
        ]
        t_serial = time.perf_counter() - t0
        assert all(o.status == "ok" for o in serial), [o.error for o in serial]

        with open_client(workers=args.workers) as client:
            client.run(warm_up, fmus)
            t0 = time.perf_counter()
            result = run_sweep(
                sweep, out / "parallel", client=client, fmu_dir=args.fmus, progress=False
            )
            t_parallel = time.perf_counter() - t0
        assert not result.failed, [r.error for r in result.failed]

    by_id = {o.run_id: o for o in serial}
    same = all(
        r.metrics[k] == getattr(by_id[r.run_id], k)
        for r in result.rows
        for k in ("w_norm_end", "int_w2", "int_u2")
    )
    busy = sum(o.wall_seconds for o in result.executed)
    serial_busy = sum(o.wall_seconds for o in serial)
    print(f"serial   (1 process):   {t_serial:7.2f} s   (run_case: {serial_busy:.2f} s)")
    print(
        f"parallel ({args.workers} workers):  {t_parallel:7.2f} s   (runs: {result.run_seconds:.2f} s, "
        f"run_case inside the workers: {busy:.2f} s; the rest: manifest, heat map)"
    )
    print(
        f"speed-up: {t_serial / t_parallel:.2f} (runs alone: {t_serial / result.run_seconds:.2f})   "
        f"identical metrics: {'yes' if same else 'NO'}"
    )


if __name__ == "__main__":
    main()
