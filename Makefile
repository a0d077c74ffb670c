# Two commands on a fresh machine with Python 3.11 and make:
#   make demo   # set up .venv, then a headless 4-robot mission over Zenoh
#   make test   # set up .venv, then the fast tiers (unit, in-process) and a process smoke set
# `make test-processes` runs the rest of the process and daemon tiers; .ci/run runs both.

PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-processes bench lint typecheck unit clean

FAST_TIERS := (unit or inprocess or smoke) and not bench and not hardware
PROCESS_TIERS := (processes or daemon) and not smoke and not bench and not hardware

$(BIN)/python:
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "make: $(PYTHON) not found; set PYTHON=/path/to/python3.11" >&2; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet -e ".[dev]"
	@touch $(STAMP)

demo: $(STAMP)
	$(BIN)/swarm-mission run examples/demo.toml --out runs/demo

test: $(STAMP) lint typecheck
	$(BIN)/python -m pytest -q -m "$(FAST_TIERS)"

test-processes: $(STAMP)
	$(BIN)/python -m pytest -q -m "$(PROCESS_TIERS)"

unit: $(STAMP)
	$(BIN)/python -m pytest -q tests/unit

lint: $(STAMP)
	$(BIN)/ruff check swarm_agent sim bridges tests

typecheck: $(STAMP)
	$(BIN)/mypy

bench: $(STAMP)
	mkdir -p bench-results
	$(BIN)/swarm-bench decision --out bench-results/decision.json
	$(BIN)/python -m pytest -q -m bench -s tests/bench

clean:
	rm -rf $(VENV) runs bench-results .pytest_cache .mypy_cache .ruff_cache
