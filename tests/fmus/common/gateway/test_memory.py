"""Memory over many instantiations: RSS per cycle, and the issue's exit-time reproducer.

The test runs the issue's 1000 cycles per FMU on one extraction, after a warm-up;
`benchmarks/runtime_memory.py` also runs them with a fresh extraction each.
"""

from __future__ import annotations

import pytest
from gwtools import run_driver

#: KiB of RSS per instantiate/step/free cycle the runtime may add (the issue's target).
RSS_PER_CYCLE_KIB = 2.0


@pytest.mark.parametrize("model", ["plant", "agents"])
def test_instantiate_step_free_cycles_do_not_grow_rss(paper_fmus, tmp_path, model):
    spec = {"fmus": [str(paper_fmus[model])], "n": 1000, "warmup": 50, "steps": 2, "fresh": False}
    report = run_driver("cycles", {**spec, "classes": []}, tmp_path)
    before, after = report["rss_kib"]
    per_cycle = (after - before) / report["cycles"]
    print(f"{model}: RSS {before:.0f} → {after:.0f} KiB, {per_cycle:.3f} KiB per cycle")
    assert per_cycle < RSS_PER_CYCLE_KIB


def test_300_fresh_extractions_of_the_agents_fmu_then_a_normal_exit(paper_fmus, tmp_path):
    """pythonfmu's binary aborted this process at exit ("corrupted double-linked list")."""
    report = run_driver("reproducer", {"fmu": str(paper_fmus["agents"]), "n": 300}, tmp_path)
    assert report == {"cycles": 300}  # and run_driver checked the exit code is 0
