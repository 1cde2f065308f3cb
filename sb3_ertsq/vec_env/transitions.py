"""Where the learning loop reads each step's transitions from.

``learn()`` needs, per env copy and per step, i_t and s_t, the action, r_{t+1}, i_{t+1} and s_{t+1} (the terminal
observation when the episode ended), whether the episode terminated, and the observation to act from next
(the reset observation after an episode end). A :class:`TransitionSource` fills preallocated buffers with exactly
that, so the compiled kernels read them without per-step Python conversions.

Two sources exist: :class:`VecEnvTransitions` adapts any SB3 ``VecEnv`` whose observations are the discretized
pair ``{"state", "cell"}`` (``DummyVecEnv``, ``SubprocVecEnv``, ...), and the built-in environments' native VecEnv
(``sb3_ertsq.vec_env.native.NativeVecEnv``) steps all copies in compiled code and fills the buffers directly.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from sb3_ertsq.representation.discretize import CELL_KEY, STATE_KEY
from sb3_ertsq.vec_env.util import DEAD_WORKER_ERRORS, dead_worker_error


class TransitionSource(ABC):
    """Buffers of one vectorized step, refreshed in place by :meth:`step_transitions`.

    Buffers (n = number of env copies, d = state dimensions):

    - ``next_state`` (n, d) float64: i_{t+1}; the terminal observation where the episode ended
    - ``next_cell`` (n,) int64: s_{t+1} = discrete(i_{t+1})
    - ``reset_state`` (n, d) float64 / ``reset_cell`` (n,) int64: what to act from next (equal to the above
      unless the episode ended, then the first observation of the next episode)
    - ``rewards`` (n,) float64, ``terminated`` (n,) bool, ``dones`` (n,) bool (terminated or truncated)
    - ``infos``: the SB3 info dicts of the step (Monitor's ``"episode"`` where an episode ended)
    """

    n_envs: int
    n_dims: int
    next_state: np.ndarray
    next_cell: np.ndarray
    reset_state: np.ndarray
    reset_cell: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    dones: np.ndarray
    infos: list[dict[str, Any]]

    def _allocate(self, n_envs: int, n_dims: int) -> None:
        self.n_envs, self.n_dims = n_envs, n_dims
        self.next_state = np.zeros((n_envs, n_dims), dtype=np.float64)
        self.next_cell = np.zeros(n_envs, dtype=np.int64)
        self.reset_state = np.zeros((n_envs, n_dims), dtype=np.float64)
        self.reset_cell = np.zeros(n_envs, dtype=np.int64)
        self.rewards = np.zeros(n_envs, dtype=np.float64)
        self.terminated = np.zeros(n_envs, dtype=np.bool_)
        self.dones = np.zeros(n_envs, dtype=np.bool_)
        self.infos = [{} for _ in range(n_envs)]

    @abstractmethod
    def step_transitions(self, actions: np.ndarray) -> int:
        """Step every copy with ``actions`` (int64, shape (n,)), fill the buffers, return how many episodes ended."""

    def chunk_workspaces(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The workspaces of :func:`~sb3_ertsq.vec_env.native_kernels.vec_step` where this source's envs step in
        compiled code, for chunked learning (:mod:`sb3_ertsq.common.chunks`); None (here): they step in Python."""
        return None

    def ended_episodes(self, returns_lengths: np.ndarray) -> list[dict[str, Any]]:
        """Monitor's ``"episode"`` entries of episodes that ended inside compiled code over :meth:`chunk_workspaces`,
        given as rows of (return, length)."""
        raise NotImplementedError(f"{type(self).__name__} steps in Python only")

    def refresh_infos(self, n_done: int) -> None:
        """After steps run in compiled code over :meth:`chunk_workspaces`: set ``infos`` to the last one's, on which
        ``n_done`` episodes ended."""
        raise NotImplementedError(f"{type(self).__name__} steps in Python only")


class VecEnvTransitions(TransitionSource):
    """Adapts any VecEnv with discretized observations ``{"state", "cell"}`` to :class:`TransitionSource`."""

    def __init__(self, venv: VecEnv) -> None:
        state_space = venv.observation_space[STATE_KEY]  # type: ignore[index]
        self.venv = venv
        self._allocate(venv.num_envs, int(np.prod(state_space.shape)))

    def step_transitions(self, actions: np.ndarray) -> int:
        try:
            observation, rewards, dones, infos = self.venv.step(actions)
        except DEAD_WORKER_ERRORS as error:
            raise dead_worker_error(self.venv, error) from error
        obs: dict[str, np.ndarray] = observation  # type: ignore[assignment]
        self.reset_state[:] = obs[STATE_KEY].reshape(self.n_envs, self.n_dims)
        self.reset_cell[:] = obs[CELL_KEY].reshape(self.n_envs)
        self.next_state[:] = self.reset_state
        self.next_cell[:] = self.reset_cell
        self.rewards[:] = rewards
        self.dones[:] = dones
        self.infos = infos
        n_done = 0
        for k in np.flatnonzero(dones):
            n_done += 1
            info = infos[k]
            terminal = info.get("terminal_observation")
            if terminal is not None:
                self.next_state[k] = np.asarray(terminal[STATE_KEY], dtype=np.float64).ravel()
                self.next_cell[k] = int(terminal[CELL_KEY])
            # SB3's VecEnvs mark truncation in the info; a truncated episode bootstraps from i_{t+1}.
            self.terminated[k] = not info.get("TimeLimit.truncated", False)
        if n_done:
            self.terminated &= self.dones
        else:
            self.terminated[:] = False
        return n_done
