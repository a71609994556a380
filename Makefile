# coavoid: two commands do all the set-up on a fresh machine.
#   make demo   create .venv, install coavoid, reproduce the paper's example into results/paper
#   make test   create .venv if needed, install Chromium if missing, check the import layers
#               (lint-imports, [tool.importlinter] in pyproject.toml), run the whole test suite
#               on every core
#   make docs   build the documentation site into site/ (strict: any warning fails)
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test test-slow lint bench docs clean venv browser

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/coavoid reproduce paper --out results/paper

# headless Chromium for tests/output/test_report.py (Debian's package; CI runs as root on Debian)
browser:
	command -v chromium >/dev/null || { S=$$([ "$$(id -u)" = 0 ] || echo sudo); \
	  $$S apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$S apt-get install -y -qq chromium; }

# the numba kernels are compiled once first, in two processes (tools/warm_kernels.py; else
# every test worker and pool worker compiles the same ones at once), then the suite runs on
# every core (pytest-xdist; a test file stays on one worker, so its module fixtures are
# built once); TEST_WORKERS=0 runs it in one process
TEST_WORKERS ?= auto
test: $(STAMP) browser
	$(BIN)/lint-imports
	$(BIN)/python tools/warm_kernels.py --jobs 2
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks examples tools
	$(BIN)/mypy
	$(BIN)/lint-imports

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_step.py --out benchmarks/results/step.json

docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --site-dir site

clean:
	rm -rf $(VENV) results build site .pytest_cache .mypy_cache .ruff_cache
