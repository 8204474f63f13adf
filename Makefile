# Every target does its own set-up on a fresh machine: venv, install, FMU build.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
FMUDIR := build/fmus

.PHONY: venv fmus demo figures test lint format bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

venv: $(STAMP)

fmus: venv
	$(BIN)/dps-cosim build --out $(FMUDIR)

demo: fmus
	$(BIN)/dps-cosim run scenarios/paper.toml --out results/paper --fmus $(FMUDIR)

# Re-run the paper's case and refresh the README's table and figures (docs/figures/).
figures: demo
	$(BIN)/dps-cosim readme results/paper

lint: venv
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: venv
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

test: fmus lint
	$(BIN)/python -m pytest

bench: fmus
	$(BIN)/python benchmarks/plant_step_cost.py
	$(BIN)/python benchmarks/cosim_vs_direct.py

clean:
	rm -rf build results .pytest_cache
