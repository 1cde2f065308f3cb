"""discrete(·) applied to the observations of any VecEnv of Box observations, in the main process."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn

from sb3_ertsq.representation.discrete_spaces import is_discrete_space, observation_points
from sb3_ertsq.representation.discretize import CELL_KEY, STATE_KEY, pair_space
from sb3_ertsq.representation.uniform_grid import UniformGrid


class VecDiscretizeObservation(VecEnvWrapper):
    """Applies discrete(·) to a Box-observation VecEnv in the main process (terminal observations included).

    :param venv: a VecEnv with flat Box observations
    :param grid: the grid of discrete(·)
    """

    def __init__(self, venv: VecEnv, grid: UniformGrid) -> None:
        space = venv.observation_space
        if not (isinstance(space, spaces.Box) or is_discrete_space(space)):
            raise TypeError(f"VecDiscretizeObservation needs Box or discrete observations, got {space}")
        super().__init__(venv, observation_space=pair_space(space, grid))
        self.grid = grid
        self.env_observation_space = space  # the space beneath discrete(·)
        self._discrete = is_discrete_space(space)

    def _points(self, obs: Any) -> np.ndarray:
        if self._discrete:
            return observation_points(self.env_observation_space, obs)[0]
        return np.asarray(obs, dtype=np.float64).reshape(-1, self.grid.n_dims)

    def _pair(self, obs: Any) -> dict[str, np.ndarray]:
        states = self._points(obs)
        return {STATE_KEY: states, CELL_KEY: self.grid.cells(states)}

    def reset(self) -> dict[str, np.ndarray]:
        return self._pair(self.venv.reset())

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        for info in infos:
            terminal = info.get("terminal_observation")
            if terminal is not None:
                state = self._points(terminal)[0] if self._discrete else np.asarray(terminal, dtype=np.float64).ravel()
                info["terminal_observation"] = {STATE_KEY: state, CELL_KEY: self.grid.cell(state)}
        return self._pair(obs), rewards, dones, infos
