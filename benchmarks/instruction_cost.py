"""The paper's `mobile` case in instructions: per communication step, through the FMI master and
the direct engine, against the kernel limit's instructions — counts that the machine's load
does not change (valgrind's callgrind counts every instruction the process executes).

Each count is the difference of two runs in fresh processes, so start-up, imports and the
first 2 s (when the delayed term still reads the initial history) cancel: the case over
T = 2.5 s and over T = 4.5 s (200 steps of h = 0.01 s apart), and the kernel loop (two
`splu(M − (1 − 1/√2)·dt·A).solve` per step, at the defaults' n_cells and dt) over 200 and
1200 steps. Printed: instructions per step of each, and FMI / kernel, direct / kernel, set
beside the wall-time ratio (`cosim_vs_direct.py`): the gap between the two is the cost of
running many short numpy calls (instruction-cache misses, dispatch) against one tight loop.
Takes about 3 minutes. Usage:
.venv/bin/python benchmarks/instruction_cost.py [--fmus build/fmus]
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper.toml"
T_SHORT, T_LONG, H = 2.5, 4.5, 0.01


def run_case_child(engine: str, stop_time: float, fmus: Path) -> None:
    from orchestrator.config.scenario import load_scenario
    from orchestrator.run.runner import fmus_for, run_case

    case = load_scenario(PAPER).case("mobile")
    case = dataclasses.replace(case, master=dataclasses.replace(case.master, stop_time=stop_time))
    built = fmus_for(case, fmus) if engine == "fmi" else None
    run = run_case(case, engine, built, **({"direct_substeps": 1} if engine == "direct" else {}))
    if not run.ok:
        sys.exit(f"{engine}: {run.error}")


def run_kernel_child(steps: int) -> None:
    import numpy as np
    import scipy.sparse.linalg as spla

    from fmus.common.steps import step_count
    from fmus.plant.config import PlantConfig
    from fmus.plant.core import _D
    from fmus.plant.space import mass_and_stiffness

    cfg = PlantConfig()
    internal = int(step_count(H / cfg.dt_max))
    dt = H / internal
    m, s = mass_and_stiffness(cfg.n_unknowns, cfg.dx)
    lu = spla.splu((m - (_D * dt) * (-cfg.a1 * s + cfg.a2 * m)).tocsc())
    b = np.random.default_rng(0).normal(size=cfg.n_unknowns)
    for _ in range(steps * internal):
        lu.solve(b)
        lu.solve(b)


def instructions(*child: str) -> int:
    """Instructions executed by this script run as `child`, under callgrind."""
    out = subprocess.run(
        [
            "valgrind",
            "--tool=callgrind",
            "--callgrind-out-file=/dev/null",
            sys.executable,
            __file__,
            "--child",
            *child,
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    found = re.search(r"I\s+refs:\s+([\d,]+)", out.stderr)
    if out.returncode != 0 or found is None:
        sys.exit(f"callgrind run {child} failed:\n{out.stderr[-2000:]}")
    return int(found.group(1).replace(",", ""))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fmus", type=Path, default=ROOT / "build" / "fmus")
    parser.add_argument("--child", nargs="+", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        kind, *rest = args.child
        if kind == "kernel":
            run_kernel_child(int(rest[0]))
        else:
            run_case_child(kind, float(rest[0]), Path(rest[1]))
        return
    if shutil.which("valgrind") is None:
        sys.exit("valgrind is not installed (make sysdeps installs it)")
    from orchestrator.config.scenario import load_scenario
    from orchestrator.run.runner import fmus_for

    # Built here if the sources changed since the last build: a build inside one counted
    # child and not the other would be counted as steps.
    fmus_for(load_scenario(PAPER).case("mobile"), args.fmus)
    steps = round((T_LONG - T_SHORT) / H)
    per_step = {}
    for engine in ("fmi", "direct"):
        long = instructions(engine, str(T_LONG), str(args.fmus))
        short = instructions(engine, str(T_SHORT), str(args.fmus))
        per_step[engine] = (long - short) / steps
    per_step["kernel"] = (instructions("kernel", "1200") - instructions("kernel", "200")) / 1000
    kernel = per_step["kernel"]
    print(f"paper case `mobile`, h = {H} s, instructions per communication step (t in 2.5..4.5 s)")
    for name, value in per_step.items():
        ratio = "" if name == "kernel" else f"   {name} / kernel = {value / kernel:.2f}"
        print(f"  {name:7s} {value / 1e6:6.3f} M{ratio}")


if __name__ == "__main__":
    main()
