# Two commands on a fresh machine (Python >= 3.10 and a C compiler):
#   make run    the main job on the bundled default robot (writes out/demo/report.md)
#   make test   the test suite
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: run test bench install clean docs-figures

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $@

install: $(VENV)/.installed

run: $(VENV)/.installed
	$(BIN)/ccik demo --out out/demo

test: $(VENV)/.installed
	$(BIN)/python -m pytest

# The comparison's figures and report in docs/figures (README.md shows them and quotes its
# numbers): regenerate them with this command so that they cannot drift from the code.
docs-figures: $(VENV)/.installed
	$(BIN)/ccik compare --out docs/figures > docs/figures/compare.txt

bench: $(VENV)/.installed
	$(BIN)/ccik bench all --json out/bench.json

clean:
	rm -rf $(VENV) out .pytest_cache
