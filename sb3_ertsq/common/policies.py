"""The tabular policy: a Q-table over the cells of discrete(·), acting greedily (or ε-greedily while learning).

Learned arrays are registered as torch buffers (sharing memory with the numpy views the compiled kernels update),
so SB3's ``save``/``load`` and ``get_parameters``/``set_parameters`` restore them bit-exactly, as arrays — never
pickled objects.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy

from sb3_ertsq.common.model_file import (
    DamagedModelFileError,
    read_model_file,
    space_from_json,
    space_to_json,
    write_model_file,
)
from sb3_ertsq.core.files import atomic_write
from sb3_ertsq.representation.base import Representation
from sb3_ertsq.representation.discretize import CELL_KEY, STATE_KEY
from sb3_ertsq.representation.factory import make_representation
from sb3_ertsq.representation.uniform_grid import UniformGrid, cells_of

# The arguments a policy file saves (TabularPolicy.save)
POLICY_ARGUMENTS = (
    "grid_bins", "grid_low", "grid_high", "initial_q_value", "representation", "representation_kwargs",
)  # fmt: skip


def q_table_shape(representation: Representation, n_actions: int) -> tuple[int, int]:
    """The Q-table's shape: one row per row of the representation, one column per action."""
    return representation.n_rows, n_actions


class ArrayBank(th.nn.Module):
    """Named numpy arrays kept as torch buffers: saved by SB3 as state dicts and loaded in place."""

    def add(self, name: str, array: np.ndarray) -> np.ndarray:
        """Register ``array`` and return the numpy view kernels should use. The callers hand over freshly allocated
        arrays, so one that owns C-contiguous writeable memory becomes the buffer as it is (no transient second copy
        of a large table); any other is copied."""
        owned = array.flags.owndata and array.flags.c_contiguous and array.flags.writeable
        self.register_buffer(name, th.from_numpy(array if owned else np.array(array, order="C", copy=True)))
        return self.view(name)

    def view(self, name: str) -> np.ndarray:
        tensor = getattr(self, name)
        assert isinstance(tensor, th.Tensor)
        return tensor.numpy()

    def views(self) -> dict[str, np.ndarray]:
        return {name: buffer.numpy() for name, buffer in self.named_buffers()}


class TabularPolicy(BasePolicy):
    """Greedy policy over a Q-table ``q_table[cell, action]`` (float64, shape (n_cells, n_actions)).

    :param observation_space: the discretized space ``{"state": Box, "cell": Discrete(n_cells)}``
    :param action_space: a ``Discrete`` action space
    :param grid_bins: cells per state dimension of discrete(·)
    :param grid_low: lower grid bounds per state dimension
    :param grid_high: upper grid bounds per state dimension
    :param initial_q_value: the value every Q(s, a) starts from
    :param representation: how Q is represented (:mod:`sb3_ertsq.representation.factory`): ``"grid"``, one value
        per cell and action, or ``"tile_coding"``
    :param representation_kwargs: the representation's arguments (tile coding: ``tilings``, ``tiles``, ``size``)
    :param q_representation: the representation itself, where the algorithm builds it (the tree's partition);
        None builds ``representation`` from its name
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        action_space: spaces.Discrete,
        grid_bins: list[int],
        grid_low: list[float],
        grid_high: list[float],
        initial_q_value: float = 0.0,
        representation: str = "grid",
        representation_kwargs: dict[str, Any] | None = None,
        q_representation: Representation | None = None,
    ) -> None:
        super().__init__(observation_space, action_space)
        self.grid = UniformGrid(grid_bins, grid_low, grid_high)
        self.initial_q_value = float(initial_q_value)
        self.representation = representation
        self.representation_kwargs = None if representation_kwargs is None else dict(representation_kwargs)
        self.q_representation = (
            make_representation(representation, self.representation_kwargs, self.grid)
            if q_representation is None
            else q_representation
        )
        self.n_actions = int(action_space.n)
        self.arrays = ArrayBank()
        initial = self.q_representation.initial_weight(self.initial_q_value)
        self.q_table = self.arrays.add("q_table", np.full(q_table_shape(self.q_representation, self.n_actions), initial))

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            grid_bins=self.grid.bins.tolist(),
            grid_low=self.grid.low.tolist(),
            grid_high=self.grid.high.tolist(),
            initial_q_value=self.initial_q_value,
            representation=self.representation,
            representation_kwargs=self.representation_kwargs,
        )
        return data

    def save(self, path: str) -> None:
        """Save the policy alone (its constructor arguments and Q-table), as JSON and arrays: no pickles."""
        if self.representation == "tree_partition":
            raise ValueError("a policy on the tree's partition needs the tree: save the model (model.save) instead")
        arguments = self._get_constructor_parameters()
        data = {
            "policy": type(self).__name__,
            "observation_space": space_to_json(self.observation_space),
            "action_space": space_to_json(self.action_space),
            "arguments": {name: arguments[name] for name in POLICY_ARGUMENTS},
        }
        atomic_write(path, lambda handle: write_model_file(handle, data, {"policy": {"q_table": self.q_table}}))

    @classmethod
    def load(cls, path: str, device: th.device | str = "auto") -> TabularPolicy:
        """Load a policy saved by :meth:`save`, without unpickling anything (DamagedModelFileError if it is not one)."""
        with Path(path).open("rb") as handle:
            file = read_model_file(handle, str(path))
        data = file.data
        if data.get("policy") != cls.__name__:
            raise DamagedModelFileError(f"{path} does not hold a {cls.__name__} (it holds {data.get('policy')!r})")
        try:
            observation_space, action_space = space_from_json(data["observation_space"]), space_from_json(data["action_space"])
            if not isinstance(observation_space, spaces.Dict) or not isinstance(action_space, spaces.Discrete):
                raise TypeError(f"the spaces {observation_space} / {action_space} are not a tabular policy's")
            policy = cls(observation_space, action_space, **data["arguments"])
        except (KeyError, TypeError, ValueError) as error:
            raise DamagedModelFileError(f"{path}: the policy's arguments are not valid: {error}") from error
        q_table = file.arrays["policy"].get("q_table")
        if q_table is None or q_table.shape != policy.q_table.shape or not np.all(np.isfinite(q_table)):
            raise DamagedModelFileError(f"{path}: the Q-table is missing, of the wrong shape, or not finite")
        np.copyto(policy.q_table, q_table)
        return policy

    def observation_cells(self, observation: np.ndarray | dict[str, np.ndarray]) -> tuple[np.ndarray, bool]:
        """The cells s = discrete(i) of a single or batched observation, and whether it was batched.

        Accepts the continuous state i (shape (d,) or (n, d)) or the discretized pair ``{"state", "cell"}``.
        """
        d = self.grid.n_dims
        if isinstance(observation, dict):
            if CELL_KEY in observation:
                cells = np.asarray(observation[CELL_KEY])
                if not np.issubdtype(cells.dtype, np.integer) or cells.ndim > 1:
                    raise ValueError(f"observation['cell'] must be an int or a 1-D int array, got {cells!r}")
                if np.any((cells < 0) | (cells >= self.grid.n_cells)):
                    raise ValueError(f"observation['cell'] must lie in [0, {self.grid.n_cells}), got {cells}")
                return cells.reshape(-1).astype(np.int64), cells.ndim == 1
            if STATE_KEY not in observation:
                raise ValueError(
                    f"a dict observation needs the keys '{STATE_KEY}' and/or '{CELL_KEY}', got {list(observation)}"
                )
            observation = observation[STATE_KEY]
        points = np.asarray(observation, dtype=np.float64)
        if points.shape == (d,):
            batched = False
        elif points.ndim == 2 and points.shape[1] == d:
            batched = True
        else:
            raise ValueError(f"expected an observation of shape ({d},) or (n, {d}), got shape {points.shape}")
        if not np.all(np.isfinite(points)):
            raise ValueError(f"observation contains non-finite values: {points}")
        points = np.ascontiguousarray(points.reshape(-1, d))
        cells = np.empty(points.shape[0], dtype=np.int64)
        cells_of(points, self.grid.low, self.grid.high, self.grid.bins, cells)
        return cells, batched

    def observation_states(self, observation: np.ndarray | dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, bool]:
        """The points i (n, d) and cells s = discrete(i) (n,) of a single or batched observation, and whether it was
        batched (:meth:`observation_cells`). A representation that reads the point needs it: an observation of cells
        alone is refused then."""
        cells, batched = self.observation_cells(observation)
        if isinstance(self.q_representation, UniformGrid):
            return np.zeros((cells.size, self.grid.n_dims)), cells, batched
        if isinstance(observation, dict):
            if STATE_KEY not in observation:
                raise ValueError(
                    f"a {self.representation} policy reads Q at the state: the observation needs the key '{STATE_KEY}'"
                )
            observation = observation[STATE_KEY]
        points = np.ascontiguousarray(np.asarray(observation, dtype=np.float64).reshape(-1, self.grid.n_dims))
        return points, cells, batched

    def action_values(self, points: np.ndarray, cells: np.ndarray) -> np.ndarray:
        """Q(s, ·) of each state (n, A), from its points and cells (:meth:`observation_states`)."""
        return self.q_representation.action_values(self.q_table, points, cells)

    def greedy_actions(self, points: np.ndarray, cells: np.ndarray) -> np.ndarray:
        """argmax_a Q(s, a) per state; ties go to the lowest action (deterministic)."""
        return np.argmax(self.action_values(points, cells), axis=1).astype(np.int64)

    def predict(
        self,
        observation: Any,
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        points, cells, batched = self.observation_states(observation)
        actions = self.greedy_actions(points, cells)
        return (actions if batched else actions.reshape(())), state

    def _predict(self, observation: Any, deterministic: bool = False) -> th.Tensor:
        points, cells, _ = self.observation_states(
            {CELL_KEY: observation.cpu().numpy().astype(np.int64)} if isinstance(observation, th.Tensor) else observation
        )
        return th.from_numpy(self.greedy_actions(points, cells))

    def forward(self, observation: Any, deterministic: bool = False) -> th.Tensor:
        return self._predict(observation, deterministic)
