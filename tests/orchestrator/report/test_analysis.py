"""Stability analysis: Theorem 1's certificate and the exact frozen-position decay rate."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from helpers import PAPER

from fmus.agents.params import agents_config
from fmus.plant.core import mode_growth_rate
from fmus.plant.params import plant_config
from orchestrator.config.scenario import load_scenario
from orchestrator.report.analysis import (
    Operators,
    analyze_case,
    certificate_along,
    certificate_margin,
    frozen_decay_rate,
    lambda0,
)
from orchestrator.run.runner import run_case


@pytest.fixture(scope="module")
def paper():
    return load_scenario(PAPER)


def configs(case, **plant):
    return plant_config({**case.plant, **plant}, 2, 101), agents_config(case.agents, 2)


@pytest.mark.parametrize(
    ("a1", "a2", "a3", "tau"), [(0.003, 0.01, 0.01, 2.0), (0.02, 0.1, 0.4, 0.7)]
)
def test_decay_rate_with_gamma_zero_is_the_lambert_w_root_of_the_first_mode(paper, a1, a2, a3, tau):
    p, _ = configs(paper.case("fixed"), a1=a1, a2=a2, a3=a3, tau=tau, n_cells=400)
    alpha = frozen_decay_rate(Operators.of(p), np.array([0.2, 0.8]), np.zeros((2, 2)), tau)
    exact = mode_growth_rate(a1, a2, a3, 1.0, 1, tau).real
    print(f"Γ = 0: α = {alpha:.7f}, Lambert-W λ1 = {exact:.7f}")
    assert alpha == pytest.approx(exact, rel=2e-4)


def test_decay_rate_matches_an_exponential_fit_of_a_long_direct_run(paper):
    """Fixed agents are the frozen-position system: ‖w‖ ~ e^{αt} once the faster roots die."""
    base = paper.case("fixed")
    for theta in ((0.2, 0.8), (0.35, 0.69)):
        agents = {**base.agents, "theta0[1]": theta[0], "theta0[2]": theta[1]}
        case = dataclasses.replace(
            base,
            agents=agents,
            plant={**base.plant, "dt_max": 0.05},
            master=dataclasses.replace(base.master, stop_time=80.0, step=0.05),
        )
        run = run_case(case, "direct", direct_substeps=1)
        assert run.ok, run.error
        t, w = run.result["time"], run.result["w_norm"]
        tail = t >= 50.0
        fitted = float(np.polyfit(t[tail], np.log(w[tail]), 1)[0])
        p, a = configs(case)
        alpha = frozen_decay_rate(Operators.of(p), np.array(theta), a.gamma_matrix, 2.0)
        print(f"θ = {theta}: α = {alpha:.5f}, fitted {fitted:.5f}")
        assert fitted == pytest.approx(alpha, rel=0.02)


def test_lambda0_without_gamma_is_diffusion_and_gamma_only_raises_it(paper):
    p, a = configs(paper.case("fixed"), n_cells=400)
    ops = Operators.of(p)
    free = lambda0(ops, np.array([0.2, 0.8]), np.zeros((2, 2)))
    assert free == pytest.approx(0.003 * math.pi**2, rel=1e-4)
    assert lambda0(ops, np.array([0.2, 0.8]), a.gamma_matrix) > free
    assert lambda0(ops, np.array([0.2, 0.8]), 2 * a.gamma_matrix) > lambda0(
        ops, np.array([0.2, 0.8]), a.gamma_matrix
    )


def test_certificate_says_plainly_when_gamma_zero_already_satisfies_it(paper):
    p, a = configs(paper.case("fixed"))
    cert = certificate_along(p, a, np.array([0.0, 1.0]), np.array([[0.2, 0.8], [0.2, 0.8]]))
    assert cert.holds and cert.holds_without_gamma
    assert "certifies nothing about the agents" in cert.verdict()
    # η enters as 1/(1 − η): the sine delay of the paper has η = 0.5.
    ps, _ = configs(paper.case("mobile_tau_varying"))
    assert certificate_margin(ps, 0.1) == pytest.approx(0.01 - 2e-4 - 2e-4 / 0.5)
    # With weak diffusion and a strong reaction the feedback carries the certificate.
    pw, _ = configs(paper.case("fixed"), a1=0.0005, a2=0.005, a3=0.001)
    weak = certificate_along(pw, a, np.array([0.0]), np.array([[0.3, 0.7]]))
    print(weak.verdict())
    assert not weak.holds_without_gamma
    assert "the feedback is what the certificate rests on" in weak.verdict()


def test_analyze_case_writes_the_report_and_figures(paper, tmp_path):
    case = paper.case("mobile")
    # The report's structure, not its accuracy: a coarse grid keeps the dense eigenproblems
    # (one per trajectory point and per map cell, O(n_cells³) each) cheap.
    case = dataclasses.replace(
        case,
        master=dataclasses.replace(case.master, stop_time=1.0),
        plant={**case.plant, "n_cells": 200},
    )
    run = run_case(case, "direct", direct_substeps=1)
    report = analyze_case(case, run, tmp_path, grid_points=6)
    on_disk = json.loads((tmp_path / "analysis.json").read_text())
    assert on_disk["certificate"]["holds_without_gamma"] is True
    assert (
        len(on_disk["decay"]["alpha"]) == 6
        and on_disk["decay"]["alpha_best"]
        <= min(min(row) for row in on_disk["decay"]["alpha"]) + 1e-15
    )
    assert [Path(f).name for f in report["figures"]] == ["certificate.png", "decay_map.png"]
