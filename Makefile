# csa: two commands set everything up on a machine with only Python and pip:
#   make demo   creates .venv, installs csa, runs the whole pipeline on the bundled tasks
#   make test   creates .venv if missing, lints, runs the test suite (slow tests included)
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.csa-installed
DEMO   := build/demo

.PHONY: demo test test-fast lint bench surfaces tasks clean

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev,bench,devices]'
	@touch $(STAMP)

lint: $(STAMP)
	$(BIN)/ruff check csa_cli tests benchmarks scripts
	$(BIN)/ruff format --check csa_cli tests benchmarks scripts

test: lint
	$(BIN)/python -m pytest -n 2 -q

test-fast: $(STAMP)
	$(BIN)/python -m pytest -n 2 -q -m "not slow"

bench: $(STAMP)
	$(BIN)/python benchmarks/run_all.py

surfaces: $(STAMP)
	$(BIN)/python scripts/make_workpieces.py

tasks: $(STAMP)
	$(BIN)/python scripts/make_tasks.py

demo: $(STAMP)
	@mkdir -p $(DEMO)
	$(BIN)/csa fit-surface surfaces/cowling.stl -o $(DEMO)/cowling.surface.yaml
	$(BIN)/csa fit-surface surfaces/wing.stl -o $(DEMO)/wing.surface.yaml
	$(BIN)/csa fit-surface surfaces/plate.stl -o $(DEMO)/plate.surface.yaml
	$(BIN)/csa learn tasks/rivets.yaml -o $(DEMO)/rivets.model --plot $(DEMO)/rivets.png
	$(BIN)/csa learn tasks/polishing.yaml -o $(DEMO)/polishing.model --plot $(DEMO)/polishing.png
	$(BIN)/csa learn tasks/layup.yaml -o $(DEMO)/layup.model --plot $(DEMO)/layup.png
	@echo "demo outputs in $(DEMO)/"

clean:
	rm -rf build .pytest_cache
