# Quickstart: `make demo` runs the paper's figure-3 experiment; `make test` runs the test suite.
# The first time (or after pyproject.toml changes) either one creates .venv and installs
# ergocover into it with the dev, video and fast extras, and says so.
# Versions: constraints/ci.txt freezes every package (pip's -c), so that a new release cannot
# break `make lint` or `make test` by itself; `make constraints` refreshes it to the newest
# releases that pyproject.toml allows (then run `bash .ci/run` before committing it).
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
EXTRAS := dev,video,fast,sweep
CONSTRAINTS := constraints/ci.txt
PIP_VERSION := 26.3.1

.PHONY: demo test test-long test-slow lint layers bench constraints clean kernels

$(BIN)/python:
	@echo "creating the virtual environment $(VENV)"
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet "pip==$(PIP_VERSION)"

$(STAMP): pyproject.toml $(CONSTRAINTS) | $(BIN)/python
	@echo "installing ergocover and its $(EXTRAS) extras into $(VENV) (versions: $(CONSTRAINTS))"
	$(BIN)/python -m pip install --quiet -c $(CONSTRAINTS) -e ".[$(EXTRAS)]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/ergocover run paper-fig3 --force

# the README's test command: everything but the long runs (marker `long`, run by test-long),
# on every core (pytest-xdist; JOBS=1 for one process)
JOBS ?= auto
test: kernels
	$(BIN)/python -m pytest -q -n $(JOBS) -m "not long"

test-long: kernels
	$(BIN)/python -m pytest -q -n $(JOBS) -m long

# the numba kernels of both orders compiled once (as a user's first run does, in its child
# process), before the test workers start: each worker would otherwise compile them itself;
# seconds when they are cached already
kernels: $(STAMP)
	@tmp=$$(mktemp -d) && for s in paper-fig3 paper-fig7; do \
	  $(BIN)/ergocover run $$s -q --no-plots --out $$tmp/$$s --set simulation.duration=0.01 \
	  || exit 1; done; rm -rf $$tmp

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q --slow

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks tools
	$(BIN)/ruff format --check src tests benchmarks tools
	$(BIN)/mypy src tests benchmarks tools

# the import contracts (layers, math layers, cycles, numba only in the kernels package): a step
# of its own in .ci/run, so that a type error cannot hide a broken layer
layers: $(STAMP)
	$(BIN)/lint-imports

# newest releases allowed by pyproject.toml, in a scratch venv, frozen into $(CONSTRAINTS)
constraints:
	rm -rf .venv-refresh
	$(PYTHON) -m venv .venv-refresh
	.venv-refresh/bin/python -m pip install --quiet "pip==$(PIP_VERSION)"
	.venv-refresh/bin/python -m pip install --quiet ".[$(EXTRAS)]"
	{ sed -n '/^#/p' $(CONSTRAINTS); .venv-refresh/bin/python -m pip freeze --exclude-editable \
	  | grep -v '^ergocover'; } > $(CONSTRAINTS).new
	mv $(CONSTRAINTS).new $(CONSTRAINTS)
	rm -rf .venv-refresh
	@echo "refreshed $(CONSTRAINTS); now run: bash .ci/run"

bench: $(STAMP)
	$(BIN)/python -m benchmarks --blas-threads 1

clean:
	rm -rf $(VENV) .venv-refresh out .pytest_cache .mypy_cache .ruff_cache .hypothesis
