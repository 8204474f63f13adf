"""The summary and its claims are computed from the recorded results, never typed in."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers import PAPER

from orchestrator.config.scenario import load_scenario
from orchestrator.report.summary import summary_dict, summary_markdown, write_summary
from orchestrator.run.observers import Recorder
from orchestrator.run.runner import CaseRun

REPORT = load_scenario(PAPER).report  # the paper's reference case and the pair compared


def fake_run(case, rate: float, theta1: float, u: float = -0.1) -> CaseRun:
    """A run whose ‖w‖ decays as 0.3 e^{−rate t}, agent 1 sits at theta1, u is constant."""
    rec = Recorder({"plant": ("w_norm",), "agents": ("theta[1]", "theta[2]", "u[1]", "u[2]")})
    t = np.linspace(0, 20, 201)
    for tt in t:
        rec.times.append(float(tt))
        rec.rows.append(np.array([0.3 * np.exp(-rate * tt), theta1, 0.8, u, u]))
    return CaseRun(case, "fmi", rec.result(), wall_seconds=1.0)


@pytest.fixture
def cases():
    return load_scenario(PAPER).cases


def test_metrics_are_integrals_of_the_records(cases):
    s = summary_dict("paper", "fmi", [fake_run(cases["fixed"], 0.1, 0.2)], REPORT)
    c = s["cases"]["fixed"]
    exact = 0.09 / 0.2 * (1 - np.exp(-0.2 * 20))  # ∫ 0.09 e^{−0.2t} dt
    assert c["int_w_norm_sq"] == pytest.approx(exact, rel=1e-3)
    assert c["int_u_sq"] == pytest.approx(2 * 0.01 * 20, rel=1e-12)
    assert c["w_norm_at"]["10"] == pytest.approx(0.3 * np.exp(-1.0), rel=1e-12)
    assert c["theta_at"]["20"] == [0.2, 0.8]
    assert c["ratios_to_fixed"]["int_w2"] == 1.0


def test_the_verdict_follows_the_numbers(cases):
    fixed = fake_run(cases["fixed"], 0.10, 0.2)

    def summary(mobile: tuple[float, float], as_printed: tuple[float, float]) -> dict:
        """The summary of fixed and the two theorem 1 cases, each given (rate, theta1)."""
        mobiles = [
            fake_run(cases["mobile"], *mobile),
            fake_run(cases["mobile_as_printed"], *as_printed),
        ]
        return summary_dict("paper", "fmi", [fixed, *mobiles], REPORT)

    good = summary((0.15, 0.26), (0.07, 0.15))
    laws = good["claims"]["laws"]
    assert laws["mobile"]["beats_fixed"] and not laws["mobile_as_printed"]["beats_fixed"]
    assert "`mobile` (law `theorem1`) reproduces" in good["claims"]["verdict"]
    assert (
        "`mobile_as_printed` (law `theorem1_as_printed`) does not reproduce"
        in good["claims"]["verdict"]
    )
    # Swap the numbers: the verdict swaps with them.
    bad = summary((0.07, 0.15), (0.15, 0.26))
    assert not bad["claims"]["laws"]["mobile"]["beats_fixed"]
    assert bad["claims"]["laws"]["mobile_as_printed"]["beats_fixed"]
    assert "`mobile` (law `theorem1`) does not reproduce" in bad["claims"]["verdict"]
    assert "Lyapunov" not in bad["claims"]["verdict"]


def test_a_failed_case_is_reported_with_its_error(cases, tmp_path):
    failed = CaseRun(
        cases["mobile"],
        "fmi",
        Recorder({"plant": ("w_norm",)}).result(),
        0.1,
        error="plant: fmi2DoStep returned fmi2Error: u[1]: = nan is not finite",
    )
    s = summary_dict("paper", "fmi", [fake_run(cases["fixed"], 0.1, 0.2), failed], REPORT)
    assert s["cases"]["mobile"]["status"] == "failed"
    assert "nan is not finite" in s["cases"]["mobile"]["error"]
    js, md = write_summary(tmp_path, s)
    assert json.loads(js.read_text())["cases"]["mobile"]["status"] == "failed"
    assert "`mobile` failed: plant: fmi2DoStep" in md.read_text()
    assert "| `fixed` | `fixed` | ok |" in summary_markdown(s)
