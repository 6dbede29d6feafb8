# fjm: every target installs what it needs into .venv on first use.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
FJM    := $(BIN)/fjm
STAMP  := $(VENV)/.installed

.PHONY: help install test lint format paper gate bench clean

help:  ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  %-14s %s\n", $$1, $$2}'

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[dev,dask]"
	@touch $(STAMP)

install: $(STAMP)  ## create .venv and install fjm with its dev tools

test: $(STAMP)  ## lint, unit tests and the CI gate of CNN against RBF
	$(BIN)/ruff check fjm_cli tests bench
	$(BIN)/ruff format --check fjm_cli tests bench
	$(BIN)/python -m pytest -q
	$(MAKE) --no-print-directory gate

lint: $(STAMP)  ## ruff check
	$(BIN)/ruff check fjm_cli tests bench

format: $(STAMP)  ## ruff format
	$(BIN)/ruff format fjm_cli tests bench

bench: $(STAMP)  ## speed of the compiled loop against solve_ivp, measured in one run
	$(BIN)/python bench/bench_loop.py

clean:  ## remove results and caches (keeps .venv)
	rm -rf results/* .pytest_cache .ruff_cache
	find . -name __pycache__ -prune -exec rm -rf {} +

paper: $(STAMP)  ## reproduce the paper's comparison (CNN, like-for-like RBF, Liu's RBF) into results/paper/
	$(FJM) compare configs/paper/cnn.yaml configs/paper/rbf.yaml configs/paper/rbf-liu.yaml \
		--out results/paper --force

gate: $(STAMP)  ## the CI comparison: CNN must beat Liu's RBF on ITAE and max steady-state error
	$(FJM) compare configs/paper/cnn.yaml configs/paper/rbf-liu.yaml \
		--gate itae,max_ss_error --out results/ci-gate --force --no-plots
