# Every target builds its own virtual environment first, so each works as the first command on a fresh clone.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
LOCK   := requirements.lock
# The lock tool, itself pinned; it runs from its own venv so that the project's venv holds exactly the lock.
UV_VERSION ?= 0.13.15
LOCK_VENV  := $(VENV)/lock-tool
LOCK_FLAGS ?=

.PHONY: reproduce test test-fast lint bench status lock clean clean-results help mutants

help:
	@echo "make reproduce   build every figure (results/figures/*.png) from cached or fresh tables, then results/report.html"
	@echo "make test        lint (ruff) and run the whole test suite (what CI runs: before landing a change)"
	@echo "make test-fast   lint and the tests not marked slow (pytest -m 'not slow': no full figures, wheel, viewer,"
	@echo "                 browser, SUMO or runs of seconds), for the edit-test loop: about a minute on 2 cores"
	@echo "make mutants     apply each mutant of tests/mutants/mutants.toml to a scratch copy, run its tests (docs/mutants.md)"
	@echo "make lint        ruff over accplat/ and tests/ (settings in pyproject.toml)"
	@echo "make bench       measure the kernel against the baselines (writes results/bench.json)"
	@echo "make status      which stored results are current, stale, missing or corrupt (exit 1 unless all current)"
	@echo "make lock        re-resolve $(LOCK) from pyproject.toml (LOCK_FLAGS=--upgrade for the newest versions)"
	@echo "make clean       remove the virtual environment and generated results"

# Exact versions with hashes from the lock (pip and the build backend included), then the package itself
# without resolving anything again; `pip check` fails if pyproject.toml asks for something the lock lacks
# (run `make lock`).
$(STAMP): pyproject.toml $(LOCK)
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "error: $(PYTHON) not found; set PYTHON=/path/to/python3.11" >&2; exit 2; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --require-hashes -r $(LOCK)
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation -e .
	$(BIN)/python -m pip check
	@touch $(STAMP)

# Runtime + test dependencies of pyproject.toml, plus pip and setuptools (the venv's installer and build
# backend), for every platform, with the hashes of every file. Keeps the current pins that still fit unless
# LOCK_FLAGS says otherwise (--upgrade, --upgrade-package NAME).
lock:
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "error: $(PYTHON) not found; set PYTHON=/path/to/python3.11" >&2; exit 2; }
	test -x $(LOCK_VENV)/bin/uv || { $(PYTHON) -m venv $(LOCK_VENV) && $(LOCK_VENV)/bin/python -m pip install --quiet uv==$(UV_VERSION); }
	printf 'pip\nsetuptools>=68\n' | $(LOCK_VENV)/bin/uv pip compile pyproject.toml - --extra test --generate-hashes \
		--universal --fork-strategy fewest --python-version 3.11 --custom-compile-command "make lock" --quiet $(LOCK_FLAGS) -o $(LOCK)

reproduce: $(STAMP)
	$(BIN)/accplat reproduce
	$(BIN)/accplat report

# pytest-xdist workers (CI has 2 cores); --dist loadgroup keeps a file's tests, and all the tests that read the
# shipped experiments' tables, on one worker each (tests/conftest.py). TEST_WORKERS=0 runs in this process.
TEST_WORKERS ?= 2
PYTEST := $(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadgroup

test: lint
	$(PYTEST)

# The markers are registered in pyproject.toml; tests/conftest.py marks whole files and folders slow.
test-fast: lint
	$(PYTEST) -m "not slow"

# Not part of `make test`: run it before landing a change to a numeric module (docs/mutants.md).
# MUTANTS_FLAGS: e.g. --verbose (how each mutant was caught), --only NAME ..., --list.
MUTANTS_FLAGS ?=
mutants: $(STAMP)
	$(BIN)/python tests/mutants/run.py $(MUTANTS_FLAGS)

lint: $(STAMP)
	$(BIN)/ruff check accplat tests

bench: $(STAMP)
	$(BIN)/accplat bench

status: $(STAMP)
	$(BIN)/accplat status

clean-results:
	find results -mindepth 1 ! -name README.md -exec rm -rf {} +

clean: clean-results
	rm -rf $(VENV)
