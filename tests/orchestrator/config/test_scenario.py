"""Scenario files: the shipped paper scenario, and refusals that name the key and the reason."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import pytest
from helpers import PAPER, PAPER_CASES

from orchestrator.config.scenario import ScenarioError, load_scenario

if TYPE_CHECKING:
    from pathlib import Path

MINIMAL = """
[master]
stop_time = 1.0
step = 0.01

[cases.a]
description = "a"
{extra}
"""


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


def test_paper_scenario_has_the_cases_and_the_paper_values():
    sc = load_scenario(PAPER)
    assert list(sc.cases) == list(PAPER_CASES)
    laws = {n: c.agents["law"] for n, c in sc.cases.items()}
    assert laws == {
        "uncontrolled": "off",
        "fixed": "fixed",
        "mobile": "theorem1",
        "mobile_as_printed": "theorem1_as_printed",
        "corollary1": "corollary1",
        "mobile_tau_varying": "theorem1",
    }
    fixed = sc.case("fixed")
    assert (fixed.agents["theta0[1]"], fixed.agents["theta0[2]"]) == (0.2, 0.8)
    assert [fixed.agents[f"Gamma[{i},{j}]"] for i in (1, 2) for j in (1, 2)] == [20, 10, 10, 20]
    assert math.isinf(fixed.agents["R"]) and fixed.agents["r[1]"] == 20.0
    assert (fixed.plant["a1"], fixed.plant["a2"], fixed.plant["a3"], fixed.plant["tau"]) == (
        0.003,
        0.01,
        0.01,
        2.0,
    )
    tv = sc.case("mobile_tau_varying").plant
    assert (tv["delay_profile"], tv["tau"], tv["tau_amp"], tv["tau_omega"]) == (
        "sine",
        2.0,
        0.5,
        1.0,
    )
    text = PAPER.read_text()
    assert "unsaid" in text and "R" in text and "r_i" in text


@pytest.mark.parametrize(
    ("extra", "phrase"),
    [
        ("plant = { a11 = 1.0 }", "unknown key 'a11' in table [cases.a.plant]"),
        ("[plant]\nepsilon = 0.1", "unknown key 'epsilon' in table [plant]"),
        ("[agents]\nGama = [[1.0]]", "unknown key 'Gama' in table [agents]"),
        ("[solver]\nx = 1", "unknown key 'solver' in table [top level]"),
        ("colour = 1", "unknown key 'colour' in table [cases.a]"),
        ('plant = { a1 = "fast" }', "a1: = 'fast' has the wrong type: it must be a real number"),
        (
            "plant = { n_cells = 200.5 }",
            "n_cells: = 200.5 has the wrong type: it must be an integer",
        ),
        ("plant = { a1 = -1.0 }", "a1: = -1 is invalid: the diffusion coefficient a1 must be > 0"),
        ("plant = { eps = 0.6 }", "2ε < l"),
        ("agents = { m = [1.0, 1.0, 1.0] }", "m: has 3 entries but n_agents = 2"),
        ("agents = { Gamma = [[20.0, 10.0], [5.0, 20.0]] }", "Gamma[1,2]: = 10 but Gamma[2,1] = 5"),
        ('agents = { law = "theorem9" }', "valid values are 'theorem1'"),
        ("master = { step = 0.03 }", "does not divide"),
        ('master = { scheme = "newton" }', "scheme"),
    ],
)
def test_bad_scenarios_are_refused_with_key_and_reason(tmp_path, extra, phrase):
    with pytest.raises(ScenarioError) as err:
        load_scenario(write(tmp_path, MINIMAL.format(extra=extra)))
    assert phrase in str(err.value), str(err.value)


def test_not_toml_and_missing_file(tmp_path):
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(write(tmp_path, "[master\nstep = "))
    with pytest.raises(ScenarioError, match="does not exist"):
        load_scenario(tmp_path / "nope.toml")


def test_unknown_case_lists_the_cases():
    with pytest.raises(ScenarioError, match="cases are uncontrolled, fixed"):
        load_scenario(PAPER).case("mobiel")
