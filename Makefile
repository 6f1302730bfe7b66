# The README's two commands: `make demo` and `make test`. Each sets up its own .venv.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo reproduce test test-slow lint bench soak clean

# The package is installed editable in strict mode (a tree of links to the files, which mypy reads too):
# a module added or removed (a folder's time changes) installs it again.
$(STAMP): pyproject.toml emulator filter_service protocol tools
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "Python >= 3.11 is required, found " + sys.version)'
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet --config-settings editable_mode=strict -e '.[dev]'
	@touch $@

demo: $(STAMP)
	$(VENV)/bin/sdins demo --out results/demo

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy

test: $(STAMP) lint
	$(PY) -m pytest

reproduce: $(STAMP)
	$(VENV)/bin/sdins reproduce --out results/paper

bench: $(STAMP)
	$(VENV)/bin/sdins bench --json docs/bench.json --readme README.md

test-slow: $(STAMP)
	$(PY) -m pytest -m slow tests

soak: $(STAMP)
	$(PY) -m pytest -m soak -s tests

clean:
	rm -rf $(VENV) results build *.egg-info .pytest_cache .mypy_cache .ruff_cache
