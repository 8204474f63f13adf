# Every target does its own set-up on a fresh machine: venv, install, FMU build.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
FMUDIR := build/fmus

.PHONY: venv cofmupy fmus demo figures test lint format bench fuzz clean sysdeps

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

venv: $(STAMP)

# cofmupy pins pythonfmu==0.6.3 and fmpy==0.3.20: the third-party tests run it from its own venv.
COFMUPY := .venv-cofmupy
$(COFMUPY)/.installed-stamp:
	$(PYTHON) -m venv $(COFMUPY)
	$(COFMUPY)/bin/python -m pip install --quiet --upgrade pip
	$(COFMUPY)/bin/python -m pip install --quiet cofmupy==1.0.0
	touch $@

cofmupy: $(COFMUPY)/.installed-stamp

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
	$(BIN)/mypy
	$(BIN)/dps-cosim docs --check

format: venv
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

# Debian packages the tests need: libtbb12 for ecos (ecospy's binaries link libtbb.so.12),
# unzip for the C host (tests/chost/fmi_host.c), valgrind for the runtime's memory-safety
# tests (tests/orchestrator/fmu/test_valgrind.py).
# Quiet when installed; skipped where there is no apt-get.
sysdeps:
	@if command -v apt-get >/dev/null 2>&1 && ! (dpkg -s libtbb12 && dpkg -s unzip && dpkg -s valgrind) >/dev/null 2>&1; then \
		SUDO=$$([ "$$(id -u)" = 0 ] || echo sudo); \
		$$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq libtbb12 unzip valgrind; \
	fi

test: fmus lint sysdeps cofmupy
	$(BIN)/python -m pytest

bench: fmus sysdeps
	$(BIN)/python benchmarks/plant_step_cost.py
	$(BIN)/python benchmarks/agents_step_cost.py
	$(BIN)/python benchmarks/accuracy_study.py --fmus $(FMUDIR)
	$(BIN)/python benchmarks/cosim_vs_direct.py
	$(BIN)/python benchmarks/instruction_cost.py --fmus $(FMUDIR)
	$(BIN)/python benchmarks/sweep_speedup.py --fmus $(FMUDIR)
	$(BIN)/python benchmarks/runtime_memory.py --fmus $(FMUDIR)
	$(BIN)/python benchmarks/step_control.py --fmus $(FMUDIR)

# Random trials against the built FMUs (fuzz/): FUZZ_TRIALS per FMU, each with a 30 s watchdog,
# in two worker processes; exits non-zero when a target is missed (crash, hang, fmi2Fatal, a
# silent non-finite output, a state round trip that is not bit-exact, any other broken promise).
FUZZ_TRIALS ?= 1000
FUZZ_SEED   ?= 1
fuzz: fmus
	$(BIN)/python -m fuzz --fmus $(FMUDIR) --trials $(FUZZ_TRIALS) --seed $(FUZZ_SEED) --workers 2 --timeout 30

clean:
	rm -rf build results .pytest_cache
