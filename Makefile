# csa: two commands set everything up on a machine with only Python and pip:
#   make demo   creates .venv, installs csa, runs the whole pipeline on the bundled tasks
#   make test   creates .venv if missing, lints, runs the test suite (slow tests included)
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.csa-installed
DEMO   := build/demo

.PHONY: demo demos test test-fast lint bench surfaces tasks clean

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

# The whole pipeline on the bundled tasks: fit the work pieces, learn the tasks, replay
# the simulated expert's bundled traces under the three conditions, report.
DEMO_TASKS      := rivets polishing layup
DEMO_CONDITIONS := manual divisible corrective
DEMO_SEEDS      := 0 1 2

demo: $(STAMP)
	@mkdir -p $(DEMO)/runs
	$(BIN)/csa fit-surface surfaces/cowling.stl -o $(DEMO)/cowling.surface.yaml
	$(BIN)/csa fit-surface surfaces/wing.stl -o $(DEMO)/wing.surface.yaml
	$(BIN)/csa fit-surface surfaces/plate.stl -o $(DEMO)/plate.surface.yaml
	@for t in $(DEMO_TASKS); do \
	  $(BIN)/csa learn tasks/$$t.yaml -o $(DEMO)/$$t.model --plot $(DEMO)/$$t.png || exit 1; \
	done
	@for t in $(DEMO_TASKS); do for c in $(DEMO_CONDITIONS); do for s in $(DEMO_SEEDS); do \
	  echo "csa run $(DEMO)/$$t.model --condition $$c --trace demos/traces/$${t}_$${c}_s$$s.csv"; \
	  $(BIN)/csa run $(DEMO)/$$t.model --condition $$c \
	    --trace demos/traces/$${t}_$${c}_s$$s.csv --participant P$$((s + 1)) --trial 1 \
	    -o $(DEMO)/runs/$${t}_$${c}_s$$s > /dev/null || exit 1; \
	done; done; done
	$(BIN)/csa report $(DEMO)/runs/* --tlx demos/tlx_example.csv --paired-tests -o $(DEMO)/report
	@echo "demo outputs in $(DEMO)/ (report: $(DEMO)/report/report.md)"

demos: $(STAMP)
	$(BIN)/python scripts/make_demos.py

clean:
	rm -rf build .pytest_cache
