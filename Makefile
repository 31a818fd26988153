# flexmpc: the two commands of the README, each doing all its set-up on a fresh machine.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
OUT ?= demo_out

.PHONY: demo test test-all lint bench clean browser

## browser: headless Chromium and its driver for the HMI's browser tests (Debian/Ubuntu, as
## root); quietly nothing elsewhere, where those tests skip and say why.
browser:
	@if command -v chromium >/dev/null 2>&1 && command -v chromedriver >/dev/null 2>&1; then :; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium chromium-driver) \
	    >/dev/null 2>&1 || echo "make: chromium could not be installed; the browser tests will skip"; \
	else echo "make: no chromium and no apt-get as root; the browser tests will skip"; fi

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test]"
	touch $(STAMP)

## make demo: identify, control and report on the embedded twin; results in $(OUT)/
demo: $(STAMP)
	$(BIN)/flexmpc demo --out $(OUT)

## make test: lint and the full test suite (as CI runs it)
test: $(STAMP) browser
	$(BIN)/ruff check src tests benchmarks scripts examples
	$(BIN)/python -m pytest -q -m "not slow"

## make test-all: also the slow tests (long closed loops, full tables)
test-all: $(STAMP) browser
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks scripts examples

bench: $(STAMP)
	$(BIN)/python benchmarks/twin_speed.py

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache build src/*.egg-info
