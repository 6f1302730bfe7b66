# The README's two commands: `make demo` and `make test`. Each sets up its own .venv.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo reproduce test test-slow test-vcan test-loaded lint docs bench soak clean link browser

# The package is installed editable in strict mode (a tree of links to the files, which mypy reads too);
# `link` links it again when a module was added or removed (a find and a cmp when nothing changed).
$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "Python >= 3.11 is required, found " + sys.version)'
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet --config-settings editable_mode=strict -e '.[dev]'
	@$(MODULES) > $(VENV)/.modules
	@touch $@

MODULES := find emulator filter_service protocol tools \( -name '*.py' -o -name '*.toml' -o -name '*.dbc' \) -not -path '*/__pycache__/*' | LC_ALL=C sort

link: $(STAMP)
	@$(MODULES) > $(VENV)/.modules.new
	@cmp -s $(VENV)/.modules.new $(VENV)/.modules || { echo "modules added or removed: linking the package again"; \
	  $(PY) -m pip install --quiet --no-deps --config-settings editable_mode=strict -e . && \
	  mv $(VENV)/.modules.new $(VENV)/.modules; }

demo: link
	$(VENV)/bin/sdins demo --out results/demo

lint: link
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy

docs: link  # (not --quiet: it would hide the warnings that --strict turns into errors)
	@mkdir -p build
	@$(VENV)/bin/mkdocs build --strict > build/mkdocs.log 2>&1 || { cat build/mkdocs.log; exit 1; }
	@echo "docs built into build/site (mkdocs --strict)"

# two workers (pytest-xdist): the suite in half the time on two cores; every test is made for a busy host
test: link lint docs browser
	$(PY) -m pytest -n 2 --durations=15

# the browser the rerun web viewer's test drives (tests/test_watch.py): Debian's headless shell, through
# Playwright's Python package; where it cannot be installed (not root, no apt) the test says why it skips
BROWSER := /usr/bin/chromium-headless-shell
browser:
	@if [ -x $(BROWSER) ]; then :; \
	elif ! command -v apt-get > /dev/null; then echo "browser: no apt-get here: tests/test_watch.py's browser test will skip"; \
	else SUDO=""; [ "$$(id -u)" = 0 ] || SUDO="sudo -n"; \
	  if [ -n "$$SUDO" ] && ! sudo -n true 2> /dev/null; then echo "browser: not root and no sudo: the browser test will skip"; \
	  else echo "browser: installing chromium-headless-shell (Debian's package) for the browser test"; \
	    DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -q chromium-headless-shell > build-browser.log 2>&1 || \
	    { $$SUDO apt-get update -q >> build-browser.log 2>&1 && \
	      DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -q chromium-headless-shell >> build-browser.log 2>&1; } || \
	    { tail -5 build-browser.log; echo "browser: the install failed: the browser test will skip"; }; \
	    rm -f build-browser.log; fi; fi

reproduce: link
	$(VENV)/bin/sdins reproduce --out results/paper

bench: link
	$(VENV)/bin/sdins bench --json docs/bench.json --table docs/performance.md

test-slow: link
	$(PY) -m pytest -m slow tests -n 2 --durations=15

# the tests marked vcan, for real: vcan0 on a Debian kernel in a small VM (qemu; tools/vm/, docs/vcan.md)
test-vcan: link
	PY=$(PY) tools/vm/test_vcan.sh

# the suite with every core kept busy by another process (tools/loaded_test.sh)
test-loaded: link
	PY=$(PY) tools/loaded_test.sh -n 2

soak: link
	$(PY) -m pytest -m soak -s tests

clean:
	rm -rf $(VENV) results build *.egg-info .pytest_cache .mypy_cache .ruff_cache
