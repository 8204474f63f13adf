"""Memory of the FMU runtime over many instantiations, each case in a fresh process.

- one extraction, N instantiate/step/free cycles per FMU (the issue's target: < 2 KiB of RSS
  per cycle over 1000 cycles), with the sys.path entries, model classes and model objects
  left afterwards;
- a fresh extraction per cycle (fmpy loads and unloads the gateway every time).

The first 50 cycles are a warm-up (imports, caches, the heap's first growth).
Usage: .venv/bin/python benchmarks/runtime_memory.py [--cycles N] [--fmus build/fmus]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from orchestrator.fmu.build import MODELS, BuildOptions, build_fmu

ROOT = Path(__file__).resolve().parents[1]
DRIVER = ROOT / "tests" / "fmus" / "common" / "gateway" / "gwdriver.py"
WARMUP = 50


def run(fmu: Path, cycles: int, fresh: bool, classes: list[str]) -> tuple[dict, float]:
    """The driver's `cycles` scenario in a fresh interpreter; its report and wall seconds."""
    spec = {
        "fmus": [str(fmu)],
        "n": cycles,
        "warmup": WARMUP,
        "steps": 2,
        "fresh": fresh,
        "classes": classes,
    }
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        out = subprocess.run(
            [sys.executable, str(DRIVER), "cycles", json.dumps(spec)],
            check=True,
            capture_output=True,
            text=True,
            env=env,
            cwd=tmp,
        ).stdout
    return json.loads(out.strip().splitlines()[-1]), time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=1000)
    parser.add_argument("--fmus", type=Path, default=ROOT / "build" / "fmus")
    args = parser.parse_args()
    out = args.fmus.resolve()  # the driver runs in a temporary folder
    fmus = {m: build_fmu(m, BuildOptions(), out) for m in MODELS}
    print(f"{'FMU':8} {'extraction':12} {'cycles':>6} {'RSS before':>11} {'after':>9} "
          f"{'KiB/cycle':>9} {'s':>6}  left behind")  # fmt: skip
    for model, fmu in fmus.items():
        for fresh in (False, True):
            cycles = args.cycles if not fresh else max(args.cycles // 3, 1)
            report, seconds = run(fmu, cycles, fresh, [MODELS[model][1]])
            before, after = report["rss_kib"]
            left = (
                f"sys.path +{report['sys_path_growth']}, classes {report['classes']}, "
                f"objects {report['instances']}"
            )
            print(
                f"{model:8} {'fresh' if fresh else 'one':12} {cycles:6d} {before:9.0f} K "
                f"{after:7.0f} K {(after - before) / cycles:9.3f} {seconds:6.1f}  {left}"
            )


if __name__ == "__main__":
    main()
