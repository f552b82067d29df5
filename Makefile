# Two commands on a fresh machine (Python >= 3.10 and a C compiler):
#   make run    the main job on the bundled default robot (writes out/demo/report.md)
#   make test   the test suite
#   make test-fast  the suite without the tests marked slow (quick checks while editing)
#   make test-long  the statistical acceptance runs that make test leaves out (minutes each)
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: run test test-fast test-long test-timed bench install clean docs-figures docs-readme

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $@

install: $(VENV)/.installed

run: $(VENV)/.installed
	$(BIN)/ccik demo --out out/demo

test: $(VENV)/.installed
	$(BIN)/python -m pytest -n 2 --dist worksteal -m "not long"

test-fast: $(VENV)/.installed
	$(BIN)/python -m pytest -n 2 --dist worksteal -m "not slow and not long"

# The statistical acceptance runs (minutes each: 50 seeded rod calibrations, 10,000 obstacle steps, ...).
test-long: $(VENV)/.installed
	$(BIN)/python -m pytest -m long

# Times `make test` and records it in docs/figures/test_time.txt, which README.md quotes.
test-timed: $(VENV)/.installed
	$(BIN)/python docs/figures/time_tests.py make test

# Every figure README.md quotes, regenerated: the comparison's report, figures and compare.txt in
# docs/figures, the other commands' figures in docs/figures/figures.json, and the README's quotes
# rewritten from it (tests/test_readme.py checks them). One source: SOURCE=compare (or circle,
# bench_fk, test_time); docs-readme only rewrites the README from figures.json.
docs-figures: $(VENV)/.installed
	$(BIN)/python docs/figures/make_figures.py $(SOURCE)

docs-readme: $(VENV)/.installed
	$(BIN)/python docs/figures/make_figures.py --readme

bench: $(VENV)/.installed
	$(BIN)/ccik bench all --json out/bench.json

clean:
	rm -rf $(VENV) out .pytest_cache
