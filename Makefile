# Set-up and checks. `make train` and `make test` install everything they need first.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# On machines with a local CPU build of torch 2.13.0 this pin avoids a multi-GB CUDA download;
# elsewhere use e.g. `make install TORCH_SPEC=torch`. The package itself does not pin torch.
TORCH_SPEC ?= torch==2.13.0
PYTEST_ARGS ?= -n 2 -q

.PHONY: install train test lint type format check bench clean clean-numba

$(BIN)/activate:
	$(PYTHON) -m venv $(VENV)

$(VENV)/.installed: $(BIN)/activate pyproject.toml
	$(BIN)/pip install --upgrade pip
	$(BIN)/pip install "$(TORCH_SPEC)"
	$(BIN)/pip install -e ".[dev]"
	touch $@

install: $(VENV)/.installed

# The main job: train ERTS-Q on the built-in maze with the paper's settings, with a progress bar.
train: install
	$(BIN)/sb3-ertsq train --algo ertsq --env MazeEnv-v0 --seed 0 --tensorboard-log runs --save-path runs/ertsq_maze

test: install
	$(BIN)/python -m pytest $(PYTEST_ARGS)

lint: install
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

type: install
	$(BIN)/mypy

format: install
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

check: lint type test

bench: install
	$(BIN)/python benchmarks/bench_speed.py

# numba's on-disk cache does not notice edits in other files that a cached kernel calls: clear it after editing kernels.
clean-numba:
	find sb3_ertsq envs -name "*.nbi" -delete -o -name "*.nbc" -delete

clean: clean-numba
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
