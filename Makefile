# The one entry point for set-up, checks and the main job.
#   make reproduce   train + tune + evaluate + report (built-in defaults), into runs/reproduce
#   make test        lint, format check, type check and the fast test suite
PYTHON ?= python3.11
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.skydock-installed

.PHONY: venv test test-all lint reproduce bench docs clean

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

clean:
	rm -rf $(VENV) build src/*.egg-info
