"""What a model file of :mod:`sb3_ertsq.common.model_file` holds for an algorithm, and reading it back, field by field.

:meth:`~sb3_ertsq.common.base_class.TabularAlgorithm.load` puts the pieces together: it rebuilds the model the way the
constructor builds it, so every saved value is validated as a constructor argument would be (a file holding
``learning_rate=50`` is refused as a user passing it would be), then checks every array against the shape and dtype
the model allocates and against the model components' invariants, and only then copies the arrays in: a damaged file
never loads half-way. The ``**kwargs`` of ``load`` override saved arguments and are validated the same way, as the
user's own input. Nothing here depends on the algorithms: the functions take any SB3 ``BaseAlgorithm``.
"""

from __future__ import annotations

import contextlib
import inspect
import io
import math
import pathlib
from collections import deque
from collections.abc import Iterator
from typing import Any, BinaryIO, cast

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_ertsq.common.model_file import (
    DamagedModelFileError,
    ModelFile,
    space_from_json,
    space_to_json,
)
from sb3_ertsq.common.schedules import schedule_from_json, schedule_to_json
from sb3_ertsq.core.rng import RNG_STATE_SIZE
from sb3_ertsq.core.validation import shown
from sb3_ertsq.representation.discrete_spaces import is_discrete_space
from sb3_ertsq.representation.discretize import STATE_KEY, discretized_space, state_space_of
from sb3_ertsq.representation.uniform_grid import UniformGrid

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
    "transition_model": "last",
    "max_outcomes": 16,
    "trace_decay": 0.0,
}
# Constructor arguments that files written by earlier versions may hold, and why they are no longer taken: such a
# file loads, the value is dropped.
REMOVED_ARGUMENTS = {
    "planner_start_method": "the planner process always starts as a fresh interpreter of its own (docs/planner.md)",
}
# The training counters a model file carries.
COUNTERS = ("num_timesteps", "_total_timesteps", "_num_timesteps_at_start", "_episode_num", "_n_updates", "n_envs")


def constructor_arguments(model: BaseAlgorithm) -> dict[str, Any]:
    """The arguments that rebuild ``model`` with its constructor (hyperparameters and settings), as it holds them."""
    names = [name for name in inspect.signature(type(model).__init__).parameters if name not in NOT_SAVED]
    arguments = {name: getattr(model, STORED_AS.get(name, name)) for name in names}
    for name in SCHEDULED:
        arguments[name] = schedule_to_json(name, arguments[name], model._current_progress_remaining)
    return arguments


def file_data(model: BaseAlgorithm, grid: UniformGrid) -> dict[str, Any]:
    """The JSON part of ``model``'s file (``grid``: its discrete(·))."""
    return {
        "algorithm": type(model).__name__,
        "arguments": constructor_arguments(model),
        "grid": {"bins": grid.bins.tolist(), "low": grid.low.tolist(), "high": grid.high.tolist()},
        "observation_space": space_to_json(model.discretized_observation_space),  # type: ignore[attr-defined]
        # the env's own space (model.observation_space) and its id where it has one (older files: neither)
        "env_observation_space": space_to_json(model.observation_space),
        "env_id": model.env_id,  # type: ignore[attr-defined]
        "action_space": space_to_json(model.action_space),
        "counters": {name: getattr(model, name) for name in COUNTERS},
        "progress_remaining": model._current_progress_remaining,
        "episodes": list(model.ep_info_buffer or []),
        "successes": list(model.ep_success_buffer or []),
    }


@contextlib.contextmanager
def opened_source(source: str | pathlib.Path | io.IOBase) -> Iterator[tuple[bytes | BinaryIO, str]]:
    """A model file given by path (``.zip`` added when missing, as ``save`` does) or open file, as
    :func:`~sb3_ertsq.common.model_file.read_model_file` takes it (a path is opened and read in place, not whole into
    memory; a stream that cannot seek is read whole), with its name for messages."""
    if isinstance(source, (str, pathlib.Path)):
        path = pathlib.Path(source)
        if not path.exists() and path.suffix == "":
            path = path.with_suffix(".zip")
        if not path.exists():
            raise FileNotFoundError(f"no model file at {path}")
        if path.is_dir():
            raise IsADirectoryError(f"{path} is a directory, not a model file")
        with path.open("rb") as handle:
            yield handle, str(path)
        return
    origin = getattr(source, "name", "the given file")
    if isinstance(source, io.TextIOBase):
        raise TypeError(f"a model file must be opened in binary mode, got {type(source).__name__}")
    if source.seekable():
        yield cast(BinaryIO, source), origin
        return
    raw = source.read()
    if not isinstance(raw, bytes):
        raise TypeError(f"a model file must be opened in binary mode, got {type(source).__name__}")
    yield raw, origin


def saved_arguments(cls: type[BaseAlgorithm], file: ModelFile, origin: str) -> dict[str, Any]:
    names = [name for name in inspect.signature(cls.__init__).parameters if name not in NOT_SAVED]
    if not file.legacy:
        arguments = file.data.get("arguments")
        if not isinstance(arguments, dict):
            raise DamagedModelFileError(f"{origin}: the file holds no constructor arguments")
        arguments = {name: value for name, value in arguments.items() if name not in REMOVED_ARGUMENTS}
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


def saved_grid(file: ModelFile, origin: str) -> UniformGrid:
    data = file.data
    try:
        if file.legacy:
            return UniformGrid(data["_grid_bins"], data["_grid_low"], data["_grid_high"])
        return UniformGrid(data["grid"]["bins"], data["grid"]["low"], data["grid"]["high"])
    except (KeyError, TypeError, ValueError, OverflowError, ArithmeticError) as error:
        raise DamagedModelFileError(f"{origin}: no valid discretization grid ({error})") from error


def saved_spaces(file: ModelFile, grid: UniformGrid, origin: str) -> tuple[spaces.Space, spaces.Space]:
    if file.legacy:
        # the spaces were pickled: rebuilt from the grid and the Q-table's width
        n_actions = file.arrays["policy"]["q_table"].shape[1] if "q_table" in file.arrays["policy"] else 0
        state = spaces.Box(grid.low, grid.high, dtype=np.float64)
        return discretized_space(state, grid), spaces.Discrete(int(n_actions) or 1)
    try:
        return space_from_json(file.data["observation_space"]), space_from_json(file.data["action_space"])
    except (KeyError, TypeError, ValueError, OverflowError, ArithmeticError) as error:
        raise DamagedModelFileError(f"{origin}: the spaces are not valid ({error})") from error


def saved_env_space(file: ModelFile, discretized: spaces.Space, origin: str) -> spaces.Space:
    """The env's own observation space of ``file``: a Box of the grid's shape beneath discrete(·), or the discretized
    space itself (an env given discretized); an older file without one: the discretized space's state part."""
    description = None if file.legacy else file.data.get("env_observation_space")
    if description is None:
        return discretized[STATE_KEY]  # type: ignore[index]
    try:
        space = space_from_json(description)
    except (KeyError, TypeError, ValueError, OverflowError, ArithmeticError) as error:
        raise DamagedModelFileError(f"{origin}: the env's observation space is not valid ({error})") from error
    state = discretized[STATE_KEY]  # type: ignore[index]
    fits = space == discretized or (
        (isinstance(space, spaces.Box) or is_discrete_space(space))
        and state_space_of(space).shape == state.shape
        and np.array_equal(state_space_of(space).low.astype(np.float64), state.low)
        and np.array_equal(state_space_of(space).high.astype(np.float64), state.high)
    )
    if not fits:
        raise DamagedModelFileError(f"{origin}: the env's observation space {space} does not fit the grid's {discretized}")
    return space


def saved_env_id(file: ModelFile, origin: str) -> str | None:
    """The registered id of the env ``file``'s model learned on (None: it had none, or an older file)."""
    env_id = None if file.legacy else file.data.get("env_id")
    if env_id is not None and not (isinstance(env_id, str) and 0 < len(env_id) <= 256):
        raise DamagedModelFileError(f"{origin}: env_id must be a string of 1 to 256 characters, got {shown(env_id)}")
    return env_id


def restore_counters(model: BaseAlgorithm, file: ModelFile, origin: str) -> None:
    """The training counters, progress and episode statistics of ``file`` into ``model``, each checked for the type
    and range SB3's logging and ``learn()`` take (a file holding anything else is damaged, naming the entry)."""
    data = file.data
    counters = data if file.legacy else data.get("counters", {})
    if not isinstance(counters, dict):
        raise DamagedModelFileError(f"{origin}: the training counters are not a JSON object (got {shown(counters)})")
    for name in COUNTERS:
        value = counters.get(name, getattr(model, name, 0))
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < 2**63:
            raise DamagedModelFileError(f"{origin}: the counter {name} = {shown(value)} is not an int in [0, 2**63)")
        setattr(model, name, value)
    if model.n_envs < 1:
        model.n_envs = 1
    progress = data.get("_current_progress_remaining" if file.legacy else "progress_remaining", 1.0)
    if isinstance(progress, bool) or not isinstance(progress, (int, float)) or not 0.0 <= progress <= 1.0:
        raise DamagedModelFileError(f"{origin}: the progress remaining = {shown(progress)} is not a number in [0, 1]")
    model._current_progress_remaining = float(progress)
    episodes = [] if file.legacy else data.get("episodes", [])
    if not isinstance(episodes, list) or not all(_is_episode(episode) for episode in episodes):
        raise DamagedModelFileError(
            f"{origin}: the episode statistics are not a list of records with finite numbers r and l (got {shown(episodes)})"
        )
    successes = [] if file.legacy else data.get("successes", [])
    if not isinstance(successes, list) or not all(isinstance(success, bool) for success in successes):
        raise DamagedModelFileError(f"{origin}: the success statistics are not a list of booleans (got {shown(successes)})")
    model.ep_info_buffer = deque(episodes, maxlen=model._stats_window_size)
    model.ep_success_buffer = deque(successes, maxlen=model._stats_window_size)


def _is_episode(record: Any) -> bool:
    """Whether ``record`` is an episode record as SB3's logging reads it: finite numbers under r and l (and t, where
    it is there, as Monitor writes it)."""
    return isinstance(record, dict) and all(
        not isinstance(record.get(key), bool) and isinstance(record.get(key), (int, float)) and math.isfinite(record[key])
        for key in ("r", "l", "t")
        if key in record or key != "t"
    )


def parameter_arrays(parameters: dict[str, dict[str, Any]]) -> dict[str, dict[str, np.ndarray]]:
    """A ``get_parameters()`` dict (torch tensors by group, the policy's named ``arrays.<name>``) as a model file's
    arrays by group and name."""
    return {
        group: {
            name.removeprefix("arrays.") if group == "policy" else name: value.detach().cpu().numpy()
            for name, value in state.items()
        }
        for group, state in parameters.items()
    }


def array_problems(
    expected: dict[str, dict[str, np.ndarray]], given: dict[str, dict[str, np.ndarray]], components: dict[str, Any]
) -> list[str]:
    """Why the arrays ``given`` (by group and name) cannot replace the model's arrays ``expected``: a missing or
    unexpected array, a shape or dtype the model does not have, a non-finite Q-table, an invalid PRNG state, or a model
    component (by buffer prefix) whose arrays break its invariants. Empty when they can."""
    problems = []
    for group, named in expected.items():
        arrays = given.get(group, {})
        missing, unexpected = sorted(set(named) - set(arrays)), sorted(set(arrays) - set(named))
        if missing or unexpected:
            problems.append(f"{group}: missing arrays {missing}, unexpected {unexpected}")
            continue
        for name, live in named.items():
            array = arrays[name]
            if array.shape != live.shape or array.dtype != live.dtype:
                found, needed = f"{array.dtype}{list(array.shape)}", f"{live.dtype}{list(live.shape)}"
                problems.append(f"{group}/{name} is {found}, the model needs {needed}")
    if problems:
        return problems
    if not np.all(np.isfinite(given["policy"]["q_table"])):
        problems.append("the Q-table holds non-finite values")
    rng = given["learner_state"]["rng_state"]
    if rng.shape != (RNG_STATE_SIZE,) or not np.any(rng):
        problems.append("the PRNG state is invalid")
    for prefix, component in components.items():
        own = {name: given["learner_state"][f"{prefix}_{name}"] for name in component.ARRAY_NAMES}
        # validated where they are (a file's arrays are read writeable and C-ordered); a copy only of what is not
        adoptable = all(array.flags.c_contiguous and array.flags.writeable for array in own.values())
        try:
            type(component).from_arrays(own, copy=not adoptable, validate=True, **component.config)
        except (TypeError, ValueError) as error:
            problems.append(f"the {component.description} is inconsistent: {error}")
    return problems
