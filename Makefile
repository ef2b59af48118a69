# Quick start: `make run` (set up and reproduce Section 5) and `make test` (set up and run the tests).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test test-slow bench lint mutants clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e ".[all,test,lint]"
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/omnilpv reproduce --out results/

# The default suite on TEST_WORKERS processes (pytest-xdist; 0: in this process). Work stealing: an idle worker
# takes tests from the other's queue, so the two finish together (a file's module fixtures may then be built
# on both; measured from a cold cache: 113 s of tests against 123 s with one worker per file). numba's
# on-disk cache is shared: a kernel compiled by one worker is loaded by the other.
TEST_WORKERS ?= 2
test: $(STAMP)
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist worksteal

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow
	HYPOTHESIS_PROFILE=long $(BIN)/python -m pytest -q -p no:xdist tests/test_properties.py

# ruff (rules F, I, B, UP; line length 120), ruff's formatter, and mypy on src/ (settings in pyproject.toml)
lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks tools examples
	$(BIN)/ruff format --check src tests benchmarks tools examples
	$(BIN)/mypy

# The documentation site (mkdocs, strict: a broken link, page or reference fails) into build/site/.
.PHONY: docs
docs: $(STAMP)
	$(BIN)/python -m pip install --quiet -e ".[docs]"
	$(BIN)/python -m mkdocs build --strict

bench: $(STAMP)
	$(BIN)/python benchmarks/run.py

# Mutation testing (MUTANTS.md): mutmut over the modules that carry the guarantees, two workers,
# then the scripted kernel mutants. Long (about half an hour on 2 cores).
mutants: $(STAMP)
	$(BIN)/python -m pip install --quiet -e ".[test,mutants]"
	$(BIN)/python tools/mutants/run_mutmut.py --max-children 2
	$(BIN)/python tools/mutants/kernel_mutants.py

clean:
	rm -rf $(VENV) results .pytest_cache
