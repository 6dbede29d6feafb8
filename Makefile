# fjm: every target installs what it needs into .venv on first use.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
FJM    := $(BIN)/fjm
STAMP  := $(VENV)/.installed
CORE   := $(VENV)/.core

.PHONY: help install test test-floors lint format paper gate bench plans fuzz sweep-gains sweep-order scenarios robustness robust robust-chain ablation tune chain chain-scenarios campaign clean

help:  ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  %-14s %s\n", $$1, $$2}'

# the paper needs only the core: a fresh clone's `make paper` installs that, compiles the paper's
# loop and runs; the extras (tests, Dask, Optuna, pandas/xarray) come with the first other target
$(CORE): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e .
	$(BIN)/fjm warm neural
	@touch $(CORE)

$(STAMP): $(CORE)
	$(BIN)/python -m pip install --quiet -e ".[dev,dask,tune,data]"
	@touch $(STAMP)

install: $(STAMP)  ## create .venv, install fjm with its dev tools, compile the paper's loop

test: $(STAMP)  ## lint, unit tests and the CI gate of CNN against RBF
	$(BIN)/ruff check fjm_cli tests bench
	$(BIN)/ruff format --check fjm_cli tests bench
	$(BIN)/fjm warm
	$(BIN)/python -m pytest -q
	$(MAKE) --no-print-directory gate

FLOORS := .venv-floors

$(FLOORS)/.installed: pyproject.toml .ci/floors.txt
	$(PYTHON) -m venv $(FLOORS)
	$(FLOORS)/bin/python -m pip install --quiet --upgrade pip
	$(FLOORS)/bin/python -m pip install --quiet -c .ci/floors.txt -e ".[dev,tune,data]"
	@touch $@

test-floors: $(FLOORS)/.installed  ## the tests at the declared dependency floors (.ci/floors.txt)
	$(FLOORS)/bin/python -m pytest -q -x -p no:cacheprovider --ignore=tests/test_readme.py

lint: $(STAMP)  ## ruff check
	$(BIN)/ruff check fjm_cli tests bench

format: $(STAMP)  ## ruff format
	$(BIN)/ruff format fjm_cli tests bench

plans: $(STAMP)  ## record the callees a helper process compiles beside a first compile: fjm_cli/sim/plans.json
	$(BIN)/python -m fjm_cli.sim.precompile record

bench: $(STAMP)  ## speed: loop vs solve_ivp, chains, first runs and compile times, sweeps batched vs scalar, imports
	$(BIN)/python bench/bench_loop.py
	$(BIN)/python bench/bench_sweep.py
	$(BIN)/python bench/bench_imports.py

FUZZ_CASES ?= 10000
FUZZ_SEED  ?= 1

fuzz: $(STAMP)  ## the command-line fuzzer: 10,000 random cases (FUZZ_CASES, FUZZ_SEED), zero tracebacks
	$(BIN)/python tests/fuzz.py --cases $(FUZZ_CASES) --seed $(FUZZ_SEED)

clean:  ## remove what fjm wrote under results/ (folders with its .fjm.json) and caches
	$(PYTHON) -c "import pathlib, shutil; [shutil.rmtree(m.parent, ignore_errors=True) \
		for m in sorted(pathlib.Path('results').rglob('.fjm.json'), key=lambda m: -len(m.parts))]"
	find results -mindepth 1 -type d -empty -delete
	rm -rf .pytest_cache .ruff_cache
	find . -path ./.venv -prune -o -path ./.venv-floors -prune -o -name __pycache__ -prune \
		-exec rm -rf {} +

paper: $(CORE)  ## reproduce the paper's comparison (CNN, like-for-like RBF, Liu's RBF) into results/paper/
	$(FJM) compare configs/paper/cnn.yaml configs/paper/rbf.yaml configs/paper/rbf-liu.yaml \
		--out results/paper --force

gate: $(STAMP)  ## the CI comparison: CNN must beat Liu's RBF on ITAE and max steady-state error
	$(FJM) compare configs/paper/cnn.yaml configs/paper/rbf-liu.yaml \
		--gate itae,max_ss_error --out results/ci-gate --force --no-plots

GAINS    := controller.gains.*=0.5:3.0:11
LEAKAGES := controller.adaptation.leakage=0.01,0.02,0.05,0.1,0.2,0.5

sweep-gains: $(STAMP)  ## k1..k4 together 0.5-3.0 x leakage 0.01-0.5, CNN and RBF: stability maps
	$(FJM) sweep configs/paper/cnn.yaml --out results/sweeps/gains \
		--param controller.approximator.kind=chebyshev,rbf --param '$(GAINS)' --param $(LEAKAGES)

sweep-order: $(STAMP)  ## Chebyshev order 1-6 x leakage
	$(FJM) sweep configs/paper/cnn.yaml --out results/sweeps/order \
		--param controller.approximator.order=1,2,3,4,5,6 --param $(LEAKAGES)

SCENARIOS := $(sort $(wildcard configs/scenarios/*.yaml))

scenarios: $(STAMP)  ## CNN, RBF and Liu's RBF under each scenario of configs/scenarios/
	$(FJM) scenarios --out results/scenarios configs/paper/cnn.yaml configs/paper/rbf.yaml \
		configs/paper/rbf-liu.yaml $(foreach s,$(SCENARIOS),--scenario $(s)) --force

robustness: $(STAMP)  ## robustness curves: stiffness drift amplitude 0-0.6, both networks
	$(FJM) sweep configs/paper/cnn.yaml --overlay configs/scenarios/stiffness-drift.yaml \
		--out results/sweeps/robustness-stiffness --param controller.approximator.kind=chebyshev,rbf \
		--param uncertainty.parameters.stiffness.drift.amplitude=0.0:0.6:13

ROBUST_CONTROLLERS := configs/paper/cnn.yaml configs/paper/rbf-liu.yaml configs/baselines/exact.yaml \
	configs/baselines/pd.yaml configs/robust/cnn.yaml configs/robust/rbf.yaml

robust: $(STAMP)  ## every controller: nominal, scenarios, amplitude 1.0, 42-cell grid, sizes 1-6
	$(BIN)/fjm warm
	$(BIN)/python -m fjm_cli.studies.robust --out results/robust $(ROBUST_CONTROLLERS) -- $(SCENARIOS)

ABLATION_NEURAL := configs/learning/cnn.yaml configs/learning/rbf.yaml configs/learning/cnn-dob.yaml \
	configs/robust/cnn.yaml configs/robust/rbf.yaml configs/paper/cnn.yaml
ABLATION_ANCHORS := configs/baselines/pd.yaml configs/learning/dob.yaml configs/baselines/exact.yaml

campaign: $(STAMP)  ## paired Monte Carlo, 500 draws: paper CNN, Liu's RBF, PD, robust CNN and RBF -> results/campaign/
	$(BIN)/fjm warm neural model-neural pd
	$(FJM) campaign configs/paper/cnn.yaml configs/paper/rbf-liu.yaml configs/baselines/pd.yaml \
		configs/robust/cnn.yaml configs/robust/rbf.yaml --space configs/campaigns/uncertain.yaml \
		--draws 500 --seed 0 --out results/campaign

ablation: $(STAMP)  ## each neural controller against its frozen twin, PD, the observer, exact: results/ablation/summary.md
	$(BIN)/fjm warm neural model-neural exact pd
	$(BIN)/python -m fjm_cli.studies.ablation --out results/ablation --scenarios configs/scenarios \
		--neural $(ABLATION_NEURAL) --anchors $(ABLATION_ANCHORS)

CHAIN := $(filter-out configs/chain/2link-recorded.yaml,$(sort $(wildcard configs/chain/2link-*.yaml)))

chain: $(STAMP)  ## two-link chain: every controller compared, per-joint figures, gain sweeps of the CNN and the PD
	$(FJM) compare $(CHAIN) --out results/chain/compare --force
	$(FJM) sweep configs/chain/2link-neural.yaml --out results/chain/sweep-neural \
		--param '$(GAINS)' --param $(LEAKAGES)
	$(FJM) sweep configs/chain/2link-pd.yaml --out results/chain/sweep-pd \
		--param controller.kp=25,50,100,200,400 --param controller.kd=5,10,20,40,80

CHAIN_SCENARIOS := $(sort $(wildcard configs/chain/scenarios/*.yaml))

chain-scenarios: $(STAMP)  ## the two-link chain's controllers under each of configs/chain/scenarios/: results/chain/scenarios/
	$(BIN)/fjm warm chain-none chain-neural chain-model-neural chain-pd
	$(FJM) scenarios --out results/chain/scenarios $(CHAIN) \
		$(foreach s,$(CHAIN_SCENARIOS),--scenario $(s)) --force

robust-chain: $(STAMP)  ## make robust on the two-link chain (neural, model-neural, PD): results/robust-chain/
	$(BIN)/fjm warm chain-neural chain-model-neural chain-pd
	$(BIN)/python -m fjm_cli.studies.robust --out results/robust-chain configs/chain/2link-neural.yaml \
		configs/chain/2link-model-neural.yaml configs/chain/2link-pd.yaml -- $(CHAIN_SCENARIOS)

TUNED := $(foreach k,1 2 3 4,--param controller.gains.k$(k)=0.5..3.0)

tune: sweep-gains  ## tune k1..k4 of the paper CNN and the robust CNN for ITAE: results/tune/summary.md
	$(FJM) tune configs/paper/cnn.yaml $(TUNED) --objective itae --trials 80 --seed 0 \
		--out results/tune/paper-cnn -q
	$(FJM) tune configs/robust/cnn.yaml $(TUNED) --objective itae --trials 80 --seed 0 \
		--out results/tune/robust-cnn -q
	$(BIN)/python -m fjm_cli.studies.tune results/sweeps/gains results/tune/paper-cnn \
		results/tune/robust-cnn > results/tune/summary.md
	@cat results/tune/summary.md
