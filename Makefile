# csa: two commands set everything up on a machine with only Python and pip:
#   make demo   creates .venv, installs csa, runs the whole pipeline on the bundled tasks
#   make test   creates .venv if missing, lints, runs the test suite (slow tests included)
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.csa-installed
DEMO   := build/demo

.PHONY: demo demos test test-fast test-floors lint bench surfaces tasks clean

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev,bench,devices,study]'
	@touch $(STAMP)

lint: $(STAMP)
	$(BIN)/ruff check csa_cli tests benchmarks scripts
	$(BIN)/ruff format --check csa_cli tests benchmarks scripts

test: lint
	$(BIN)/python -m pytest -n 2 -q

# The log libraries at the floors pyproject.toml declares (scripts/floors.py), put in
# front of the venv's own releases without their dependencies, under the tests that use
# them (make test runs the newest releases the ranges admit)
FLOORS := build/floors
test-floors: $(STAMP)
	rm -rf $(FLOORS)
	$(BIN)/python -m pip install --quiet --no-deps --target $(FLOORS) $$($(BIN)/python scripts/floors.py)
	PYTHONPATH=$(FLOORS) $(BIN)/python -m pytest -n 2 -q tests/test_logs.py tests/test_ros2.py tests/test_viewers.py

test-fast: $(STAMP)
	$(BIN)/python -m pytest -n 2 -q -m "not slow"

bench: $(STAMP)
	$(BIN)/python benchmarks/run_all.py

surfaces: $(STAMP)
	$(BIN)/python scripts/make_workpieces.py

tasks: $(STAMP)
	$(BIN)/python scripts/make_tasks.py

# The whole pipeline on the bundled tasks: fit the work pieces, learn the tasks (with
# their plots), then the bundled simulated study (demos/study.yaml: 3 tasks x 3
# conditions x 6 participants x 2 trials, on every CPU) and its report beside the
# paper's Table I. A second `make demo` resumes the study: only missing runs are made.
demo: $(STAMP)
	@mkdir -p $(DEMO)
	$(BIN)/csa fit-surface surfaces/cowling.stl -o $(DEMO)/cowling.surface.yaml
	$(BIN)/csa fit-surface surfaces/wing.stl -o $(DEMO)/wing.surface.yaml
	$(BIN)/csa fit-surface surfaces/plate.stl -o $(DEMO)/plate.surface.yaml
	@for t in rivets polishing layup; do \
	  $(BIN)/csa learn --allow-outside tasks/$$t.yaml -o $(DEMO)/$$t.model --plot $(DEMO)/$$t.png || exit 1; \
	done
	$(BIN)/csa study run demos/study.yaml -o $(DEMO)/study
	@echo "demo outputs in $(DEMO)/ (report: $(DEMO)/study/report/report.md)"

demos: $(STAMP)
	$(BIN)/python scripts/make_demos.py

clean:
	rm -rf build .pytest_cache
