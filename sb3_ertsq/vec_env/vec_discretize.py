"""discrete(·) applied to the observations of any VecEnv of Box observations, in the main process."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn

from sb3_ertsq.representation.discretize import CELL_KEY, STATE_KEY, discretized_space
from sb3_ertsq.representation.uniform_grid import UniformGrid


class VecDiscretizeObservation(VecEnvWrapper):
    """Applies discrete(·) to a Box-observation VecEnv in the main process (terminal observations included).

    :param venv: a VecEnv with flat Box observations
    :param grid: the grid of discrete(·)
    """

    def __init__(self, venv: VecEnv, grid: UniformGrid) -> None:
        if not isinstance(venv.observation_space, spaces.Box):
            raise TypeError(f"VecDiscretizeObservation needs Box observations, got {venv.observation_space}")
        super().__init__(venv, observation_space=discretized_space(venv.observation_space, grid))
        self.grid = grid
        self.env_observation_space = venv.observation_space  # the space beneath discrete(·)

    def _pair(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        states = np.asarray(obs, dtype=np.float64).reshape(-1, self.grid.n_dims)
        return {STATE_KEY: states, CELL_KEY: self.grid.cells(states)}

    def reset(self) -> dict[str, np.ndarray]:
        return self._pair(self.venv.reset())  # type: ignore[arg-type]

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        for info in infos:
            terminal = info.get("terminal_observation")
            if terminal is not None:
                state = np.asarray(terminal, dtype=np.float64).ravel()
                info["terminal_observation"] = {STATE_KEY: state, CELL_KEY: self.grid.cell(state)}
        return self._pair(obs), rewards, dones, infos  # type: ignore[arg-type]
