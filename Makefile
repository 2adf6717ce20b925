# swingup: `make run` and `make test` set up their own virtual environment from pyproject.toml.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
EXTRAS ?= dev

.PHONY: setup run test test-fast lint bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[$(EXTRAS)]'
	touch $(STAMP)

setup: $(STAMP)

run: $(STAMP)
	$(BIN)/swingup run

# the gates: lint, types, then the tests and every docstring example
lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks examples
	$(BIN)/mypy src

test: lint
	$(BIN)/python -m pytest -q --doctest-modules src/swingup tests

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow" --doctest-modules src/swingup tests

# ARGS=--update rewrites the tracked benchmarks/results.json; by default out/bench/results.json
bench: $(STAMP)
	$(BIN)/python benchmarks/run.py $(ARGS)

clean:
	rm -rf $(VENV) out build *.egg-info src/*.egg-info
