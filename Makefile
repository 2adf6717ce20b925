# swingup: `make run` and `make test` set up their own virtual environment from pyproject.toml.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
EXTRAS ?= dev

.PHONY: setup run test test-fast lint bench docs wheel-check clean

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
	$(BIN)/ruff check src tests benchmarks examples tools
	$(BIN)/mypy src

test: lint
	$(BIN)/python -m pytest -q --doctest-modules src/swingup tests

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow" --doctest-modules src/swingup tests

# ARGS=--update rewrites the tracked benchmarks/results.json; by default out/bench/results.json
bench: $(STAMP)
	$(BIN)/python benchmarks/run.py $(ARGS)

# the documentation site into site/: the API reference, the method, the tutorials executed; every warning an error
DOCS_STAMP := $(VENV)/.docs-stamp
$(DOCS_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[$(EXTRAS),docs]'
	touch $(DOCS_STAMP)

docs: $(DOCS_STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict

# the wheel: python -m build, twine check, installed into a new venv and run from outside the checkout
wheel-check: $(STAMP)
	PY=$(BIN)/python tools/check_wheel.sh

clean:
	rm -rf $(VENV) out build dist site *.egg-info src/*.egg-info
