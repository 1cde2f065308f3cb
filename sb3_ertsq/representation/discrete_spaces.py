"""Discrete observation spaces on the uniform grid: one cell per value.

A table indexes ``Discrete(n, start)``, a flat ``MultiDiscrete`` or ``MultiBinary``, and ``Tuple`` / ``Dict`` of
those (the toy-text envs: FrozenLake and Taxi are ``Discrete``, Blackjack a ``Tuple`` of three) without a second code
path: such a space
is the uniform grid of :mod:`~sb3_ertsq.representation.uniform_grid` with ``bins[d] = n_d`` over
``[start_d, start_d + n_d)``, so each value has its own cell and the grid's row-major cell number is the mixed-radix
index of the values (first value most significant). An observation becomes the point of its values (float64, one per
dimension) and takes the same path as a Box observation from there: discrete(·), the ``{"state", "cell"}`` pair,
every table and kernel.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_ertsq.representation.uniform_grid import MAX_CELLS, UniformGrid


def discrete_dims(space: spaces.Space) -> list[tuple[int, int]] | None:
    """(start, n) of each dimension of a discrete space a table can index, in the order of its values (a ``Dict``'s
    in its keys' order); None for any other space."""
    if isinstance(space, spaces.Discrete):
        return [(int(space.start), int(space.n))]
    if isinstance(space, spaces.MultiDiscrete):
        if space.nvec.ndim != 1:
            return None
        return [(int(start), int(n)) for start, n in zip(space.start, space.nvec, strict=True)]
    if isinstance(space, spaces.MultiBinary):
        return [(0, 2)] * int(np.prod(space.shape)) if len(space.shape) == 1 else None
    if isinstance(space, (spaces.Tuple, spaces.Dict)):
        parts = space.spaces if isinstance(space, spaces.Tuple) else list(space.spaces.values())
        dims: list[tuple[int, int]] = []
        for part in parts:
            part_dims = discrete_dims(part)
            if part_dims is None:
                return None
            dims += part_dims
        return dims or None
    return None


def is_discrete_space(space: spaces.Space) -> bool:
    """Whether ``space`` is a discrete space a table indexes directly (module docstring)."""
    return discrete_dims(space) is not None


def discrete_grid(space: spaces.Space) -> UniformGrid:
    """The grid with one cell per value of the discrete ``space``."""
    dims = _dims(space)
    n_values = math.prod(n for _, n in dims)
    if n_values > MAX_CELLS:
        raise ValueError(f"the observation space {space} has {n_values} values, more than any table can hold ({MAX_CELLS})")
    starts = np.array([start for start, _ in dims], dtype=np.float64)
    sizes = np.array([n for _, n in dims], dtype=np.int64)
    return UniformGrid(sizes, starts, starts + sizes)


def discrete_state_space(space: spaces.Space) -> spaces.Box:
    """The points of the discrete ``space``'s values: a float64 Box from each dimension's first value to its last."""
    dims = _dims(space)
    low = np.array([start for start, _ in dims], dtype=np.float64)
    high = np.array([start + n - 1 for start, n in dims], dtype=np.float64)
    return spaces.Box(low, high, dtype=np.float64)


def observation_point(space: spaces.Space, observation: Any) -> np.ndarray:
    """The point (float64, one value per dimension) of one observation of the discrete ``space``."""
    if isinstance(space, spaces.Tuple):
        return np.concatenate([observation_point(part, value) for part, value in zip(space.spaces, observation, strict=True)])
    if isinstance(space, spaces.Dict):
        return np.concatenate([observation_point(part, observation[key]) for key, part in space.spaces.items()])
    return np.asarray(observation, dtype=np.float64).reshape(-1)


def point_writer(space: spaces.Space, point: np.ndarray) -> Callable[[Any], np.ndarray]:
    """A function that writes one observation of the discrete ``space`` into ``point`` (float64, (d,)) and returns
    it: one assignment for a Discrete, a flat MultiDiscrete or MultiBinary, or a Tuple of Discrete spaces (the
    toy-text envs), :func:`observation_point` for the others."""
    if isinstance(space, spaces.Discrete):

        def write_value(observation: Any) -> np.ndarray:
            point[0] = observation
            return point

        return write_value
    flat = isinstance(space, (spaces.MultiDiscrete, spaces.MultiBinary)) or (
        isinstance(space, spaces.Tuple) and all(isinstance(part, spaces.Discrete) for part in space.spaces)
    )

    def write_values(observation: Any) -> np.ndarray:
        point[:] = observation if flat else observation_point(space, observation)
        return point

    return write_values


def observation_points(space: spaces.Space, observation: Any) -> tuple[np.ndarray, bool]:
    """The points (m, d) of a single or batched observation of the discrete ``space``, and whether it was batched:
    a batch is what a VecEnv returns (an array of values per copy; a tuple or dict of such arrays)."""
    if isinstance(space, spaces.Tuple):
        parts = [observation_points(part, value) for part, value in zip(space.spaces, _items(observation, space), strict=True)]
    elif isinstance(space, spaces.Dict):
        parts = [observation_points(part, _value(observation, key)) for key, part in space.spaces.items()]
    else:
        values = np.asarray(observation, dtype=np.float64)
        d = len(_dims(space))
        vector = isinstance(space, (spaces.MultiDiscrete, spaces.MultiBinary))
        if values.shape == ((d,) if vector else ()):
            return values.reshape(1, d), False
        if values.ndim == (2 if vector else 1) and values.size == values.shape[0] * d:
            return values.reshape(-1, d), True
        what = f"{d} values" if vector else "an int"
        raise ValueError(f"an observation of {space} is {what} or a batch of them, got {observation!r}")
    batched = {batch for _, batch in parts}
    sizes = {points.shape[0] for points, _ in parts}
    if len(batched) != 1 or len(sizes) != 1:
        raise ValueError(f"the parts of an observation of {space} mix single values and batches: {observation!r}")
    return np.concatenate([points for points, _ in parts], axis=1), batched.pop()


def _items(observation: Any, space: spaces.Tuple) -> Any:
    if not isinstance(observation, (tuple, list)) or len(observation) != len(space.spaces):
        raise ValueError(f"an observation of {space} is a tuple of {len(space.spaces)} values, got {observation!r}")
    return observation


def _value(observation: Any, key: str) -> Any:
    if not isinstance(observation, dict) or key not in observation:
        raise ValueError(f"an observation of a Dict space is a dict with the key {key!r}, got {observation!r}")
    return observation[key]


def _dims(space: spaces.Space) -> list[tuple[int, int]]:
    dims = discrete_dims(space)
    if dims is None:
        raise TypeError(
            f"{space} is not a discrete space a table can index (Discrete, MultiDiscrete, MultiBinary, Tuple/Dict of them)"
        )
    return dims
