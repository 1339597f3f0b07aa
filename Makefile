# Quickstart: `make demo` runs the paper's figure-3 experiment; `make test` runs the test suite.
# The first time (or after pyproject.toml changes) either one creates .venv and installs
# ergocover into it with the dev, video and fast extras, and says so.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test test-slow lint bench clean

$(BIN)/python:
	@echo "creating the virtual environment $(VENV)"
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): pyproject.toml | $(BIN)/python
	@echo "installing ergocover and its dev, video, fast and sweep extras into $(VENV)"
	$(BIN)/python -m pip install --quiet -e ".[dev,video,fast,sweep]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/ergocover run paper-fig3 --force

test: $(STAMP)
	$(BIN)/python -m pytest -q

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q --slow

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks tools
	$(BIN)/ruff format --check src tests benchmarks tools
	$(BIN)/mypy src tests benchmarks tools
	$(BIN)/lint-imports

bench: $(STAMP)
	$(BIN)/python -m benchmarks --blas-threads 1

clean:
	rm -rf $(VENV) out .pytest_cache .mypy_cache .ruff_cache .hypothesis
