SHELL := /bin/bash
PY := .venv/bin/python
PIP := .venv/bin/pip
PKG := sb3_gasil

.PHONY: install test test-slow test-maniskill lint format type docs bench bench-quick bench-paper bench-paper-noterm train clean

install: .venv/.installed
	@bash scripts/install_vulkan.sh
	@bash scripts/install_postgres.sh
	@$(PY) -c 'from sb3_gasil.common.vulkan import install_startup_hook as h; print("[vulkan] start-up hook:", h())'

.venv/.installed: setup.cfg pyproject.toml
	@test -x $(PY) || python3 -m venv .venv
	$(PIP) install -q --upgrade pip
	$(PIP) install -q torch==2.13.0
	$(PIP) install -q -e ".[dev]"
	@touch $@

# The whole suite, spread over TEST_WORKERS processes (pytest-xdist), each test file kept in one process so that
# its module fixtures are built once; TEST_WORKERS=0 runs it in this process.
TEST_WORKERS ?= 2

test:
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile --durations=20 tests

test-slow:
	$(PY) -m pytest -q -m slow tests

# The SAPIEN tests (marked maniskill), the slow ones too: this -m replaces setup.cfg's "not slow".
test-maniskill:
	$(PY) -m pytest -q -m maniskill tests

lint:
	$(PY) -m ruff check $(PKG) tests benchmarks

format:
	$(PY) -m ruff format $(PKG) tests benchmarks

type:
	$(PY) -m mypy $(PKG)

# The documentation site (Sphinx, MyST pages, the API from the docstrings); a warning fails it, as in the tests.
docs:
	$(PY) -m sphinx -b html -W --keep-going -q docs docs/_build/html
	@echo "docs: docs/_build/html/index.html"

bench:
	$(PY) -m benchmarks.run_all

bench-quick:
	$(PY) -m benchmarks.run_all --quick

# Methods I-V and the baselines in the paper's regime (hard FastDrawer at half expert noise, the
# authors' cadence), 5 seeds, both reward forms: about an hour per form on 2 cores; resumable
# (finished runs are kept in benchmarks/results/runs/<tag>/). bench-paper: the shipped learner, with
# the config's BC term (runs/bc_mse300/; its SACfD rows get the same term: SAC + BC, the control);
# bench-paper-noterm: the paper's method without it, as the committed study ran it (runs/noise05/;
# runs/main/ is the full-noise study).
bench-paper:
	$(PY) -m benchmarks.studies.paper_regime --workers 2 --tag bc_mse300 --set bc_term.coef=300

bench-paper-noterm:
	$(PY) -m benchmarks.studies.paper_regime --workers 2 --tag noise05 --set bc_term.coef=0

# The main job on its embedded default: procedural instances, demos made on the spot.
train:
	$(PY) -m sb3_gasil.experiments.cli train --config zoo_configs/fastdrawer.yml

clean:
	rm -rf .venv .vulkan build docs/_build *.egg-info .pytest_cache
