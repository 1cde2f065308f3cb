# Set-up and checks. `make train` and `make test` install everything they need first.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# On machines with a local CPU build of torch 2.13.0 this pin avoids a multi-GB CUDA download;
# elsewhere use e.g. `make install TORCH_SPEC=torch`. The package itself does not pin torch.
TORCH_SPEC ?= torch==2.13.0
PYTEST_ARGS ?= -n 2 -q

.PHONY: install train test lint type format check bench docs clean

$(BIN)/activate:
	$(PYTHON) -m venv $(VENV)

$(VENV)/.installed: $(BIN)/activate pyproject.toml
	$(BIN)/pip install --upgrade pip
	$(BIN)/pip install "$(TORCH_SPEC)"
	$(BIN)/pip install -e ".[dev]"
	touch $@

# Compiling the kernels ahead of time makes the first learn() load them (seconds instead of 5-15 s of compiling);
# a no-op but for loading when they are compiled already (docs/benchmarks.md, cold start).
install: $(VENV)/.installed
	$(BIN)/sb3-ertsq compile

# The main job: train ERTS-Q on the built-in maze with the paper's settings, with a progress bar.
train: install
	$(BIN)/sb3-ertsq train --algo ertsq --env MazeEnv-v0 --seed 0 --tensorboard-log runs --save-path runs/ertsq_maze

test: install
	$(BIN)/python -m pytest $(PYTEST_ARGS)

lint: $(VENV)/.installed
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

type: $(VENV)/.installed
	$(BIN)/mypy

format: $(VENV)/.installed
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

check: lint type test

# The documentation site: warnings are errors and every reference must resolve (tests/test_docs.py builds it the same way).
docs: $(VENV)/.installed
	$(BIN)/python -m sphinx -W --keep-going -n -b html docs docs/_build/html

bench: install
	$(BIN)/python benchmarks/bench_speed.py

# numba's compiled kernels live in ~/.cache/sb3_ertsq/numba/<hash of the sources> (sb3_ertsq/core/numba_cache.py):
# an edit never runs stale code, so nothing needs clearing by hand (`make install` compiles the edited sources again).
clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache docs/_build
