"""Saving and loading the algorithms through the model file of :mod:`sb3_ertsq.common.model_file`.

Loading rebuilds the model the way the constructor builds it, so every saved value is validated as a constructor
argument would be (a file holding ``learning_rate=50`` is refused as a user passing it would be), then checks every
array against the shape and dtype the model allocates and against the model components' invariants, and only then
copies the arrays in: a damaged file never loads half-way. The ``**kwargs`` of ``load`` override saved arguments and
are validated the same way, as the user's own input.
"""

from __future__ import annotations

import inspect
import io
import pathlib
from collections import deque
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np
from gymnasium import spaces

from sb3_ertsq.common.discretizer import UniformGrid, discretized_space
from sb3_ertsq.common.model_file import (
    DamagedModelFileError,
    ModelFile,
    from_json,
    space_from_json,
    space_to_json,
)
from sb3_ertsq.common.rng import RNG_STATE_SIZE
from sb3_ertsq.common.schedules import schedule_from_json, schedule_to_json

if TYPE_CHECKING:
    from sb3_ertsq.common.tabular import TabularAlgorithm

AlgorithmT = TypeVar("AlgorithmT", bound="TabularAlgorithm")

# Constructor parameters that are not saved: what to learn from, and how to build it.
NOT_SAVED = frozenset({"self", "policy", "env", "device", "_init_setup_model"})
# Constructor arguments the model keeps under another name.
STORED_AS = {"stats_window_size": "_stats_window_size"}
# Constructor arguments that may be scheduled: saved as numbers or SB3 schedules (sb3_ertsq.common.schedules).
SCHEDULED = ("learning_rate", "exploration_rate")
# Constructor arguments added after model files were first written, with the value that reproduces what an older
# file's model did (which is not always the new default: older trees measured Δi in grid cells).
ADDED_ARGUMENTS: dict[str, Any] = {
    "exploration_fraction": None,
    "exploration_initial_eps": 1.0,
    "exploration_final_eps": None,
    "terminal_variance_threshold": None,
    "state_variance_units": "cells",
    "delta_q_scale": "absolute",
    "delta_q": "latest",
    "planning_counts": "leaf",
    "exploration_log": "log",
}
# The training counters a model file carries.
COUNTERS = ("num_timesteps", "_total_timesteps", "_num_timesteps_at_start", "_episode_num", "_n_updates", "n_envs")


def constructor_arguments(model: TabularAlgorithm) -> dict[str, Any]:
    """The arguments that rebuild ``model`` with its constructor (hyperparameters and settings), as it holds them."""
    names = [name for name in inspect.signature(type(model).__init__).parameters if name not in NOT_SAVED]
    arguments = {name: getattr(model, STORED_AS.get(name, name)) for name in names}
    for name in SCHEDULED:
        arguments[name] = schedule_to_json(name, arguments[name], model._current_progress_remaining)
    return arguments


def file_data(model: TabularAlgorithm) -> dict[str, Any]:
    """The JSON part of ``model``'s file."""
    grid = model.grid
    return {
        "algorithm": type(model).__name__,
        "arguments": constructor_arguments(model),
        "grid": {"bins": grid.bins.tolist(), "low": grid.low.tolist(), "high": grid.high.tolist()},
        "observation_space": space_to_json(model.observation_space),
        "action_space": space_to_json(model.action_space),
        "counters": {name: getattr(model, name) for name in COUNTERS},
        "progress_remaining": model._current_progress_remaining,
        "episodes": list(model.ep_info_buffer or []),
        "successes": list(model.ep_success_buffer or []),
    }


def file_arrays(model: TabularAlgorithm) -> dict[str, dict[str, np.ndarray]]:
    """The arrays of ``model``'s file, by group: the Q-table, then every learned array of the learner."""
    return {"policy": {"q_table": model.policy.q_table}, "learner_state": model.learner_state.views()}


def read_source(source: str | pathlib.Path | io.IOBase) -> tuple[bytes, str]:
    """The bytes of a model file given by path (``.zip`` added when missing, as ``save`` does) or open file."""
    if isinstance(source, (str, pathlib.Path)):
        path = pathlib.Path(source)
        if not path.exists() and path.suffix == "":
            path = path.with_suffix(".zip")
        if not path.exists():
            raise FileNotFoundError(f"no model file at {path}")
        if path.is_dir():
            raise IsADirectoryError(f"{path} is a directory, not a model file")
        return path.read_bytes(), str(path)
    raw = source.read()
    if not isinstance(raw, bytes):
        raise TypeError(f"a model file must be opened in binary mode, got {type(source).__name__}")
    return raw, getattr(source, "name", "the given file")


def _saved_arguments(cls: type[TabularAlgorithm], file: ModelFile, origin: str) -> dict[str, Any]:
    names = [name for name in inspect.signature(cls.__init__).parameters if name not in NOT_SAVED]
    if not file.legacy:
        arguments = file.data.get("arguments")
        if not isinstance(arguments, dict):
            raise DamagedModelFileError(f"{origin}: the file holds no constructor arguments")
        unexpected = sorted(set(arguments) - set(names))
        missing = sorted(set(names) - set(arguments) - set(ADDED_ARGUMENTS))
        if unexpected or missing:
            raise DamagedModelFileError(
                f"{origin}: the constructor arguments of {cls.__name__} do not match "
                f"(unexpected {unexpected}, missing {missing})"
            )
        arguments = {**{name: value for name, value in ADDED_ARGUMENTS.items() if name in names}, **arguments}
        try:
            return {name: schedule_from_json(name, value) if name in SCHEDULED else value for name, value in arguments.items()}
        except ValueError as error:
            raise DamagedModelFileError(f"{origin}: {error}") from error
    # sb3_ertsq 0.1: the arguments are top-level entries (bounds, when pickled, are rebuilt from the grid)
    data = file.data
    arguments = {name: data[STORED_AS.get(name, name)] for name in names if STORED_AS.get(name, name) in data}
    arguments.setdefault("bounds", [data["_grid_low"], data["_grid_high"]])
    for name, value in ADDED_ARGUMENTS.items():
        if name in names:
            arguments.setdefault(name, value)
    return arguments


def _grid(file: ModelFile, origin: str) -> UniformGrid:
    data = file.data
    try:
        if file.legacy:
            return UniformGrid(data["_grid_bins"], data["_grid_low"], data["_grid_high"])
        return UniformGrid(data["grid"]["bins"], data["grid"]["low"], data["grid"]["high"])
    except (KeyError, TypeError, ValueError) as error:
        raise DamagedModelFileError(f"{origin}: no valid discretization grid ({error})") from error


def _spaces(file: ModelFile, grid: UniformGrid, origin: str) -> tuple[spaces.Space, spaces.Space]:
    if file.legacy:
        # the spaces were pickled: rebuilt from the grid and the Q-table's width
        n_actions = file.arrays["policy"]["q_table"].shape[1] if "q_table" in file.arrays["policy"] else 0
        state = spaces.Box(grid.low, grid.high, dtype=np.float64)
        return discretized_space(state, grid), spaces.Discrete(int(n_actions) or 1)
    try:
        return space_from_json(file.data["observation_space"]), space_from_json(file.data["action_space"])
    except (KeyError, TypeError, ValueError) as error:
        raise DamagedModelFileError(f"{origin}: the spaces are not valid ({error})") from error


def load_model(cls: type[AlgorithmT], file: ModelFile, origin: str, overrides: dict[str, Any]) -> AlgorithmT:
    """A model of ``cls`` from ``file``: arguments validated by the constructor, arrays checked, then copied in."""
    algorithm = file.data.get("algorithm_name" if file.legacy else "algorithm")
    if algorithm != cls.__name__:
        raise DamagedModelFileError(f"{origin} does not hold a {cls.__name__} model (it holds {algorithm!r})")
    arguments = from_json(_saved_arguments(cls, file, origin))
    try:
        cls(env=None, _init_setup_model=False, **arguments)
    except (TypeError, ValueError) as error:
        raise DamagedModelFileError(f"{origin}: the saved {cls.__name__} arguments are not valid: {error}") from error
    # the caller's overrides are the caller's input: their errors are theirs, not the file's
    model = cls(env=None, _init_setup_model=False, **{**arguments, **overrides})
    grid = _grid(file, origin)
    model._set_grid(grid)
    model.observation_space, model.action_space = _spaces(file, grid, origin)
    model._check_spaces_against_grid(origin)
    _restore_counters(model, file, origin)
    model._update_schedules()  # β and ε where the saved progress left them
    model._setup_model()
    model._commit_arrays(file.arrays, origin)
    return model


def _restore_counters(model: TabularAlgorithm, file: ModelFile, origin: str) -> None:
    data = file.data
    counters = data if file.legacy else data.get("counters", {})
    for name in COUNTERS:
        value = counters.get(name, getattr(model, name, 0))
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise DamagedModelFileError(f"{origin}: the counter {name} = {value!r} is not a non-negative int")
        setattr(model, name, value)
    if model.n_envs < 1:
        model.n_envs = 1
    progress = data.get("_current_progress_remaining" if file.legacy else "progress_remaining", 1.0)
    model._current_progress_remaining = float(progress) if isinstance(progress, (int, float)) else 1.0
    episodes = [] if file.legacy else data.get("episodes", [])
    if not isinstance(episodes, list) or not all(isinstance(e, dict) for e in episodes):
        raise DamagedModelFileError(f"{origin}: the episode statistics are not a list of records")
    model.ep_info_buffer = deque(episodes, maxlen=model._stats_window_size)
    model.ep_success_buffer = deque([] if file.legacy else data.get("successes", []), maxlen=model._stats_window_size)


def array_problems(model: TabularAlgorithm, arrays: dict[str, dict[str, np.ndarray]]) -> list[str]:
    """Why ``arrays`` (by group and name) cannot become ``model``'s arrays; empty when they can."""
    expected = {"policy": {"q_table": model.policy.q_table}, "learner_state": model.learner_state.views()}
    problems = []
    for group, named in expected.items():
        given = arrays.get(group, {})
        missing, unexpected = sorted(set(named) - set(given)), sorted(set(given) - set(named))
        if missing or unexpected:
            problems.append(f"{group}: missing arrays {missing}, unexpected {unexpected}")
            continue
        for name, live in named.items():
            array = given[name]
            if array.shape != live.shape or array.dtype != live.dtype:
                found, needed = f"{array.dtype}{list(array.shape)}", f"{live.dtype}{list(live.shape)}"
                problems.append(f"{group}/{name} is {found}, the model needs {needed}")
    if problems:
        return problems
    q = arrays["policy"]["q_table"]
    if not np.all(np.isfinite(q)):
        problems.append("the Q-table holds non-finite values")
    rng = arrays["learner_state"]["rng_state"]
    if rng.shape != (RNG_STATE_SIZE,) or not np.any(rng):
        problems.append("the PRNG state is invalid")
    for prefix, component in model._components.items():
        own = {name: np.ascontiguousarray(arrays["learner_state"][f"{prefix}_{name}"]) for name in component.ARRAY_NAMES}
        try:
            type(component).from_arrays(own, copy=True, validate=True, **component.config)
        except (TypeError, ValueError) as error:
            problems.append(f"the {component.description} is inconsistent: {error}")
    problems.extend(model._learner_state_problems(arrays["learner_state"]))
    return problems
