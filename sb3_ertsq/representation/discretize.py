"""The wrapper that applies discrete(·) to an env: observations become the pair ``{"state": i_t, "cell": s_t}``.

The algorithms need both the continuous state i_t (for the models) and the discrete state s_t = discrete(i_t)
(for the Q-table). The wrapper therefore keeps both, so the pair travels through any VecEnv (``SubprocVecEnv``
workers included) and ``terminal_observation`` carries the pair as well.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_ertsq.representation.discrete_spaces import discrete_state_space
from sb3_ertsq.representation.uniform_grid import UniformGrid, cell_of, grid_for_space

STATE_KEY = "state"
CELL_KEY = "cell"


def discretized_space(state_space: spaces.Box, grid: UniformGrid) -> spaces.Dict:
    """The observation space of a discretized env: ``{"state": Box (float64), "cell": Discrete(n_cells)}``."""
    state = spaces.Box(
        low=state_space.low.astype(np.float64),
        high=state_space.high.astype(np.float64),
        shape=state_space.shape,
        dtype=np.float64,
    )
    return spaces.Dict({STATE_KEY: state, CELL_KEY: spaces.Discrete(grid.n_cells)})


def state_space_of(env_space: spaces.Space) -> spaces.Box:
    """The Box of the points i_t of an env's observations: a Box itself, or the values of a discrete space
    (:mod:`~sb3_ertsq.representation.discrete_spaces`)."""
    if isinstance(env_space, spaces.Box):
        return env_space
    return discrete_state_space(env_space)


def pair_space(env_space: spaces.Space, grid: UniformGrid) -> spaces.Dict:
    """The ``{"state", "cell"}`` space of an env whose observations are in ``env_space`` (a Box or a discrete space)."""
    return discretized_space(state_space_of(env_space), grid)


def is_discretized_space(space: spaces.Space) -> bool:
    return (
        isinstance(space, spaces.Dict)
        and set(space.spaces) == {STATE_KEY, CELL_KEY}
        and isinstance(space[STATE_KEY], spaces.Box)
        and isinstance(space[CELL_KEY], spaces.Discrete)
    )


class DiscretizeObservation(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Adds discrete(·) to a Box-observation env: observations become ``{"state": i_t, "cell": s_t}``.

    Matches :class:`gymnasium.wrappers.DiscretizeObservation` in its arguments and errors (``TypeError`` for a
    non-Box space, ``ValueError`` for infinite bounds), and adds explicit ``bounds`` for spaces with infinite ones
    (CartPole's velocities). It is picklable and light, so it runs inside ``SubprocVecEnv`` workers.

    :param env: the env to wrap (Box observations of shape (d,))
    :param bins: cells per dimension, an int or one per dimension
    :param bounds: optional ``(low, high)`` replacing the space's bounds for the grid
    """

    def __init__(
        self, env: gym.Env, bins: int | Sequence[int] = 10, bounds: tuple[Sequence[float], Sequence[float]] | None = None
    ) -> None:
        if not isinstance(env.observation_space, spaces.Box):
            raise TypeError(f"DiscretizeObservation is only compatible with Box observations, got {env.observation_space}")
        gym.utils.RecordConstructorArgs.__init__(self, bins=bins, bounds=bounds)
        gym.ObservationWrapper.__init__(self, env)
        self.grid = grid_for_space(env.observation_space, bins, bounds)
        self.observation_space = discretized_space(env.observation_space, self.grid)

    def observation(self, observation: Any) -> dict[str, Any]:
        state = np.asarray(observation, dtype=np.float64).ravel()
        return {STATE_KEY: state, CELL_KEY: int(cell_of(state, self.grid.low, self.grid.high, self.grid.bins))}
