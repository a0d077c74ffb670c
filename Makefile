# Two commands on a fresh machine with Python 3.11 and make:
#   make demo   # set up .venv, then a headless 4-robot mission over Zenoh
#   make test   # set up .venv, then the fast tiers (unit, in-process) and a process smoke set
# `make test-processes` runs the rest of the process and daemon tiers and the multi-host tier
# (network namespaces; root, else skipped); .ci/run runs both.
# `make test-pythons` runs the unit tier on every supported Python found (3.11 to 3.13).

PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-processes bench bench-scaling lint typecheck unit test-pythons clean

FAST_TIERS := (unit or inprocess or smoke) and not bench and not hardware
PROCESS_TIERS := (processes or daemon or multihost) and not smoke and not bench and not hardware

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

# The process tiers on two pytest workers (pytest-xdist): every test has its own namespace,
# ports and network namespaces, and the bounds they assert hold next to another mission.
WORKERS ?= 2

test-processes: $(STAMP)
	$(BIN)/python -m pytest -q -n $(WORKERS) -m "$(PROCESS_TIERS)"

unit: $(STAMP)
	$(BIN)/python -m pytest -q tests/unit

lint: $(STAMP)
	$(BIN)/ruff check swarm_agent sim bridges tests
	$(BIN)/ruff format --check swarm_agent sim bridges tests

typecheck: $(STAMP)
	$(BIN)/mypy

# The unit tier on each supported interpreter that runs here, each in its own .venv-3.X
# (made and given ".[dev]" on first use). Interpreters that do not run are named and
# skipped. With pyenv, make several versions visible at once, e.g.
#   PYENV_VERSION=3.11.7:3.12.1:3.13.0 make test-pythons
PYTHONS ?= python3.11 python3.12 python3.13
UNIT_TIER := unit and not bench and not hardware

test-pythons:
	@tested=""; skipped=""; failed=""; \
	for py in $(PYTHONS); do \
	  if ! $$py -c "import sys" >/dev/null 2>&1; then \
	    echo "test-pythons: $$py does not run here, skipped"; skipped="$$skipped $$py"; continue; \
	  fi; \
	  version=$$($$py -c "import sys; print('%d.%d' % sys.version_info[:2])"); \
	  venv=.venv-$$version; \
	  if [ ! -x $$venv/bin/python ]; then \
	    $$py -m venv $$venv && $$venv/bin/python -m pip install --quiet --upgrade pip || exit 1; \
	  fi; \
	  if [ ! $$venv/.installed -nt pyproject.toml ]; then \
	    $$venv/bin/python -m pip install --quiet -e ".[dev]" && touch $$venv/.installed || exit 1; \
	  fi; \
	  echo "test-pythons: $$($$venv/bin/python --version), unit tier"; \
	  if $$venv/bin/python -m pytest -q -p no:cacheprovider -m "$(UNIT_TIER)" tests/unit; then \
	    tested="$$tested $$version"; else failed="$$failed $$version"; fi; \
	done; \
	echo "test-pythons: passed on:$${tested:- none}; failed on:$${failed:- none}; skipped:$${skipped:- none}"; \
	[ -z "$$failed" ]

bench: $(STAMP)
	mkdir -p bench-results
	$(BIN)/swarm-bench decision --out bench-results/decision.json
	$(BIN)/python -m pytest -q -m bench -s tests/bench

# One swarm over several hosts (network namespaces; needs root): 4 to 64 robots on 1, 2
# and 4 hosts, both clocks (docs/scaling.md). About half an hour on 2 cores.
bench-scaling: $(STAMP)
	mkdir -p bench-results
	$(BIN)/python tests/bench/scaling.py --out bench-results

clean:
	rm -rf $(VENV) .venv-3.* runs bench-results .pytest_cache .mypy_cache .ruff_cache
