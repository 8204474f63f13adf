"""Parameter studies: a sweep file names a base case, a design and the parameters it varies;
each sample is one co-simulation run on a dask.distributed worker process.

    design.py    the sweep file: validation, the factorial and Latin hypercube designs, the
                 samples resolved into validated cases, deterministic run ids
    worker.py    one run per task (`run_case`), the FMUs extracted once per worker process
    run.py       the client: cluster or scheduler, the tasks, progress, resume
    manifest.py  DIR/manifest.csv, one row per run, rewritten atomically
    heatmap.py   DIR/heatmap.png, a cost over two swept parameters with the best run marked
"""

from orchestrator.sweep.design import COSTS, DESIGNS, Param, Sample, Sweep, SweepError, load_sweep
from orchestrator.sweep.manifest import Row, read_manifest
from orchestrator.sweep.run import DEFAULT_RECYCLE, SweepResult, open_client, run_sweep

__all__ = [
    "COSTS",
    "DEFAULT_RECYCLE",
    "DESIGNS",
    "Param",
    "Row",
    "Sample",
    "Sweep",
    "SweepError",
    "SweepResult",
    "load_sweep",
    "open_client",
    "read_manifest",
    "run_sweep",
]
