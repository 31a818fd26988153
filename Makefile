# flexmpc: the two commands of the README, each doing all its set-up on a fresh machine.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
OUT ?= demo_out

.PHONY: demo test test-all lint bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test]"
	touch $(STAMP)

## make demo: identify, control and report on the embedded twin; results in $(OUT)/
demo: $(STAMP)
	$(BIN)/flexmpc demo --out $(OUT)

## make test: lint and the full test suite (as CI runs it)
test: $(STAMP)
	$(BIN)/ruff check src tests benchmarks scripts examples
	$(BIN)/python -m pytest -q -m "not slow"

## make test-all: also the slow tests (long closed loops, full tables)
test-all: $(STAMP)
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks scripts examples

bench: $(STAMP)
	$(BIN)/python benchmarks/twin_speed.py

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache build src/*.egg-info
