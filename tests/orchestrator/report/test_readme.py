"""The READMEs' generated tables: current, complete, and noticed when they go stale."""

from __future__ import annotations

import shutil

from helpers import ROOT

from fmus.agents.model import AgentsModel
from fmus.plant.model import PlantModel
from orchestrator.report.readme import render, stale, variable_table


def test_the_generated_tables_are_current():
    assert stale(ROOT) == [], "a README disagrees with the models: run `dps-cosim docs`"


def test_every_variable_of_a_model_has_a_row():
    for model in (PlantModel, AgentsModel):
        table = variable_table(model)
        for var in model.variables:
            row = f"| `{var.name}" in table
            assert row == (var.causality != "local"), var.name


def test_a_stale_table_is_noticed(tmp_path):
    for rel in ("README.md", "fmus/plant/README.md", "fmus/agents/README.md"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(ROOT / rel, tmp_path / rel)
    plant = tmp_path / "fmus/plant/README.md"
    plant.write_text(plant.read_text().replace("| diffusion coefficient |", "| diffusivity |"))
    assert stale(tmp_path) == [plant]
    assert "| diffusion coefficient |" in render(tmp_path)[plant]
