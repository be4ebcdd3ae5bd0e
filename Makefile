# Every target builds its own virtual environment first, so each works as the first command on a fresh clone.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: reproduce test bench clean clean-results help

help:
	@echo "make reproduce   build every figure (results/figures/*.png) from cached or fresh tables, then results/report.html"
	@echo "make test        run the test suite"
	@echo "make bench       measure the kernel against the baselines (writes results/bench.json)"
	@echo "make clean       remove the virtual environment and generated results"

$(STAMP): pyproject.toml
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "error: $(PYTHON) not found; set PYTHON=/path/to/python3.11" >&2; exit 2; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	@touch $(STAMP)

reproduce: $(STAMP)
	$(BIN)/accplat reproduce
	$(BIN)/accplat report

test: $(STAMP)
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/accplat bench

clean-results:
	find results -mindepth 1 ! -name README.md -exec rm -rf {} +

clean: clean-results
	rm -rf $(VENV)
