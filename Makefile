# Two commands on a fresh machine (Python >= 3.10 and a C compiler):
#   make run    the main job on the bundled default robot (writes out/demo/report.md)
#   make test   the test suite
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: run test bench install clean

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

bench: $(VENV)/.installed
	$(BIN)/ccik bench all --json out/bench.json

clean:
	rm -rf $(VENV) out .pytest_cache
