# The one entry point for set-up, checks and the main job.
#   make reproduce   train + tune + evaluate + report (built-in defaults), into runs/reproduce
#   make test        lint, format check, type check and the fast test suite
PYTHON ?= python3.11
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.skydock-installed

.PHONY: venv test test-all lint reproduce bench docs ship clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	# torch first and pinned: on these machines pip takes the CPU build from local disk.
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e '.[train,dev]'
	touch $(STAMP)

venv: $(STAMP)

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks
	$(BIN)/mypy

test: lint
	$(BIN)/python -m pytest -n 2 -p no:cacheprovider

test-all: lint
	$(BIN)/python -m pytest -n 2 -p no:cacheprovider -m ''

reproduce: $(STAMP)
	$(BIN)/skydock reproduce --out runs/reproduce $(ARGS)

bench: $(STAMP)
	$(BIN)/skydock bench

docs: $(STAMP)
	$(BIN)/skydock docs --out docs/parameters.md

# Retrain everything shipped in src/skydock/data/policies/ on built-in defaults (MuJoCo; see its README).
SHIP_DIR := src/skydock/data/policies
LONG_UPDATES ?= 96
ship: $(STAMP)
	$(BIN)/skydock train --out runs/ship --seed 0 --force --quiet
	$(BIN)/skydock train --out runs/ship_long --seed 0 --force --quiet --set training.ppo.updates=$(LONG_UPDATES) --set training.checkpoint_every=8
	$(BIN)/skydock tune-pd --out runs/ship_pd --force --quiet
	$(BIN)/skydock tune-mpc --out runs/ship_mpc --force --quiet
	cp runs/ship/policy.npz $(SHIP_DIR)/ppo_default.npz
	cp runs/ship/train_metrics.json $(SHIP_DIR)/ppo_default.train_metrics.json
	cp runs/ship/policy_bc.npz $(SHIP_DIR)/bc_default.npz
	cp runs/ship_long/policy.npz $(SHIP_DIR)/ppo_long.npz
	cp runs/ship_long/train_metrics.json $(SHIP_DIR)/ppo_long.train_metrics.json
	cp runs/ship_pd/pd_gains.toml $(SHIP_DIR)/pd_default.toml
	cp runs/ship_pd/pd_tuning.json $(SHIP_DIR)/pd_default.tuning.json
	cp runs/ship_mpc/mpc_params.toml $(SHIP_DIR)/mpc_default.toml
	cp runs/ship_mpc/mpc_tuning.json $(SHIP_DIR)/mpc_default.tuning.json

clean:
	rm -rf $(VENV) build src/*.egg-info
