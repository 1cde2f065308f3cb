"""The native VecEnv of the built-in environments: all copies stepped by one compiled call.

SB3's ``DummyVecEnv`` costs ~9-11 µs a step (docs/environments.md), which caps ``learn()`` near 100k steps/s. A
:class:`NativeVecEnv` behaves as ``DummyVecEnv`` over ``DiscretizeObservation(Monitor(TimeLimit(env)))`` — the
same observations, rewards, dones and infos (Monitor's ``"episode"``, ``"terminal_observation"``,
``"TimeLimit.truncated"``) — but steps every copy in :func:`sb3_ertsq.vec_env.native_kernels.vec_step`, the kernel built on
the single envs' own step functions. The learning loop skips the dict/copy layer entirely through
:meth:`NativeVecEnv.step_transitions`, which refreshes the :class:`TransitionSource` buffers in place.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium.wrappers import OrderEnforcing, TimeLimit
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvObs, VecEnvStepReturn

from sb3_ertsq.core.rng import RNG_STATE_SIZE, seed_state
from sb3_ertsq.core.validation import check_int, check_seed
from sb3_ertsq.envs import maze, mountain_car
from sb3_ertsq.envs.actions import check_actions
from sb3_ertsq.envs.dynamics import MAZE, MOUNTAIN_CAR
from sb3_ertsq.representation.discretize import CELL_KEY, STATE_KEY, DiscretizeObservation, discretized_space
from sb3_ertsq.representation.uniform_grid import UniformGrid
from sb3_ertsq.vec_env.native_kernels import INTS_HEADER, vec_reset, vec_step, workspace_sizes, workspace_views
from sb3_ertsq.vec_env.transitions import TransitionSource

# The wrappers whose job a NativeVecEnv does, for env_is_wrapped (evaluate_policy then trusts its "episode" infos).
EMULATED_WRAPPERS: tuple[type, ...] = (DiscretizeObservation, Monitor, TimeLimit, OrderEnforcing)


class NativeVecEnv(VecEnv, TransitionSource):
    """A compiled VecEnv of ``n_envs`` copies of a built-in env, with discretized observations.

    Observations are ``{"state": (n, d) float64, "cell": (n,) int64}`` (``discretized_space`` of the env's Box
    and ``grid``). Randomness (the maze's start corners) comes from one ``sb3_ertsq.core.rng`` state per copy,
    seeded with ``seed + k`` for copy k, as ``make_vec_env`` seeds ``DummyVecEnv`` copies; ``seed(s)`` reseeds
    them at the next ``reset()``, as in SB3. Rewards are float64.

    Attributes and methods reached through ``get_attr``/``env_method`` are those of one single-env object per copy,
    which mirrors the copy's current state (for rendering and inspection); the dynamics state itself lives in the
    compiled arrays, so ``set_attr("state", ...)`` and ``env_method("step" | "reset")`` are refused.

    :param n_envs: number of env copies
    :param grid: the grid of discrete(·); None: the env's ``default_bins`` over its observation bounds
    :param seed: seed of copy 0 (copy k gets ``seed + k``); None: from the operating system's entropy
    :param render_mode: None or ``"rgb_array"``
    :param max_episode_steps: truncation length; None: the registered id's (2000 mountain car, 5000 maze)
    """

    env_id: ClassVar[str]
    env_class: ClassVar[type[mountain_car.MountainCarEnv | maze.MazeEnv]]
    kind: ClassVar[int]
    default_max_episode_steps: ClassVar[int]
    # The attributes that _bind_views() sets.
    _VIEWS: ClassVar[tuple[str, ...]] = (
        "_bins",
        "next_cell",
        "reset_cell",
        "_done_length",
        "_rng",
        "_low",
        "_high",
        "_states",
        "rewards",
        "_done_return",
        "next_state",
        "reset_state",
        "terminated",
        "dones",
    )

    def __init__(
        self,
        n_envs: int = 1,
        grid: UniformGrid | None = None,
        seed: int | None = None,
        render_mode: str | None = None,
        max_episode_steps: int | None = None,
    ) -> None:
        n_envs = check_int("n_envs", n_envs, 1)
        self._max_steps = check_int(
            "max_episode_steps", self.default_max_episode_steps if max_episode_steps is None else max_episode_steps, 1
        )
        seed = check_seed(seed)
        self._envs = [self.env_class(render_mode=render_mode) for _ in range(n_envs)]
        spec = gym.registry.get(self.env_id)
        for env in self._envs:
            env.spec = spec
        state_space = self._envs[0].observation_space
        self.env_observation_space = state_space  # the space beneath discrete(·)
        n_dims = int(state_space.shape[0])
        self.grid = self._check_grid(grid, state_space)
        # The kernels' workspaces (layout in sb3_ertsq.vec_env.native_kernels); the TransitionSource buffers are views of them.
        n_ints, n_floats = workspace_sizes(n_envs, n_dims)
        self._ints = np.zeros(n_ints, dtype=np.int64)
        self._ints[:INTS_HEADER] = (self.kind, self._max_steps, n_envs, n_dims)
        self._floats = np.zeros(n_floats, dtype=np.float64)
        self._flags = np.zeros((3, n_envs), dtype=np.bool_)
        self._bind_views()
        self._bins[:], self._low[:], self._high[:] = self.grid.bins, self.grid.low, self.grid.high
        for k in range(n_envs):
            self._rng[k] = seed_state(None if seed is None else int(seed) + k)
        self.n_envs, self.n_dims = n_envs, n_dims
        self._copies = range(n_envs)
        self._quiet_infos: list[dict[str, Any]] = [{} for _ in self._copies]
        self.infos = self._quiet_infos
        self._needs_reset = True
        self._actions: np.ndarray | None = None
        # Monitor's clock: "t" of an episode is the time since creation.
        self._t_start = time.time()
        VecEnv.__init__(self, n_envs, discretized_space(state_space, self.grid), self._envs[0].action_space)

    def _bind_views(self) -> None:
        """Point the TransitionSource buffers and the bookkeeping arrays at their slices of the workspaces."""
        (
            self._bins,
            self.next_cell,
            self.reset_cell,
            _,
            self._done_length,
            rng,
            self._low,
            self._high,
            self._states,
            self.rewards,
            _,
            self._done_return,
        ) = workspace_views(self._ints, self._floats)
        # (n, 4): one PRNG state per copy
        self._rng = rng.reshape(-1, RNG_STATE_SIZE)
        self.next_state, self.reset_state = self._states[0], self._states[1]
        self.terminated, self.dones = self._flags[0], self._flags[1]

    def __getstate__(self) -> dict[str, Any]:
        # Views do not survive pickling (each would become its own array): keep the workspaces only.
        state = self.__dict__.copy()
        for name in self._VIEWS:
            del state[name]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._bind_views()

    @property
    def max_episode_steps(self) -> int:
        """The time limit of every copy (episodes are truncated after this many steps)."""
        return self._max_steps

    def _check_grid(self, grid: UniformGrid | None, state_space: gym.spaces.Box) -> UniformGrid:
        if grid is None:
            return UniformGrid(self.env_class.default_bins, state_space.low, state_space.high)
        if not isinstance(grid, UniformGrid):
            raise TypeError(f"grid must be a UniformGrid or None, got {grid!r}")
        if grid.n_dims != state_space.shape[0]:
            raise ValueError(f"grid {grid} has {grid.n_dims} dimensions but {self.env_id} has {state_space.shape[0]}")
        return grid

    def _start_corner(self, options: dict[str, Any]) -> int:
        """The start index that reset ``options`` ask for, -1 for the env's own draw."""
        if options:
            raise ValueError(f"{self.env_id} takes no reset options, got {options!r}")
        return -1

    # ---- the VecEnv API -------------------------------------------------------------------------------------
    def reset(self) -> VecEnvObs:
        corners = np.array([self._start_corner(options) for options in self._options], dtype=np.int64)
        for k, seed in enumerate(self._seeds):
            if seed is not None:
                self._rng[k] = seed_state(int(seed))
        vec_reset(corners, self._ints, self._floats)
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in self._copies]
        self._needs_reset = False
        return self._observation()

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        if seed is None:
            # SB3 draws it from numpy's global generator; we take the operating system's entropy instead.
            seed = int(np.random.SeedSequence().entropy % (1 << 32))  # type: ignore[operator]
        return super().seed(seed)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = check_actions(actions, self._envs[0].action_space, self.num_envs)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() called without a pending step_async(actions)")
        actions, self._actions = self._actions, None
        self.step_transitions(actions)
        # DummyVecEnv marks every step's info, not only episode ends; the returned list is the caller's own.
        infos = [info if info else {"TimeLimit.truncated": False} for info in self.infos]
        return self._observation(), self.rewards.copy(), self.dones.copy(), infos

    def close(self) -> None:
        for env in self._envs:
            env.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(env, attr_name) for env in self._mirrors(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        if attr_name == "state":
            raise ValueError(
                f"{type(self).__name__} keeps the copies' states in compiled arrays; set_attr('state') "
                "cannot change them (reset() starts new episodes)"
            )
        for env in self._mirrors(indices):
            setattr(env, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        if method_name in ("step", "reset"):
            raise ValueError(
                f"{type(self).__name__} steps and resets its copies in compiled code; "
                f"env_method({method_name!r}) would only move a mirror. Use step()/reset() instead"
            )
        return [getattr(env, method_name)(*method_args, **method_kwargs) for env in self._mirrors(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        # True for the wrappers whose job this VecEnv does (Monitor's statistics, the time limit, discrete(·)).
        wrapped = any(issubclass(emulated, wrapper_class) for emulated in EMULATED_WRAPPERS)
        return [wrapped for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        if self.render_mode != "rgb_array":
            warnings.warn(
                f"The render mode is {self.render_mode}, but this method assumes it is `rgb_array` to obtain images.",
                stacklevel=2,
            )
            return [None for _ in self._copies]
        return [env.render() for env in self._mirrors(None)]

    # ---- the learning loop's fast path ----------------------------------------------------------------------
    def step_transitions(self, actions: np.ndarray) -> int:
        """Step every copy with ``actions`` (int64 (n,), not validated), refresh the buffers, return episodes ended."""
        if self._needs_reset:
            raise RuntimeError("Tried to step environment that needs reset: call reset() first")
        n_done = vec_step(actions, self._ints, self._floats, self._flags)
        self.refresh_infos(n_done)
        return n_done

    def chunk_workspaces(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self._needs_reset:
            raise RuntimeError("Tried to step environment that needs reset: call reset() first")
        return self._ints, self._floats, self._flags

    def refresh_infos(self, n_done: int) -> None:
        if n_done:
            self.infos = self._episode_infos()
        else:
            # The same list of empty dicts while nobody has changed it (consumers can skip refreshing their
            # reference, and it costs less than a new list); rebuilt as soon as a dict or the list was touched.
            quiet = self._quiet_infos
            if len(quiet) != self.n_envs or any(quiet):
                quiet = self._quiet_infos = [{} for _ in self._copies]
            self.infos = quiet

    def ended_episodes(self, returns_lengths: np.ndarray) -> list[dict[str, Any]]:
        """Monitor's ``"episode"`` entries of episodes that ended, given as rows of (return, length)."""
        elapsed = round(time.time() - self._t_start, 6)
        return [{"r": round(float(r), 6), "l": int(length), "t": elapsed} for r, length in returns_lengths]

    def _episode_infos(self) -> list[dict[str, Any]]:
        """The step's infos as DummyVecEnv(Monitor(...)) gives them for ended copies, ``{}`` for the others."""
        elapsed = round(time.time() - self._t_start, 6)
        infos: list[dict[str, Any]] = []
        for k in self._copies:
            if not self._flags[1, k]:
                infos.append({})
                continue
            infos.append(
                {
                    "episode": {"r": round(float(self._done_return[k]), 6), "l": int(self._done_length[k]), "t": elapsed},
                    "TimeLimit.truncated": bool(self._flags[2, k]),
                    "terminal_observation": {STATE_KEY: self._states[0, k].copy(), CELL_KEY: int(self.next_cell[k])},
                }
            )
            self.reset_infos[k] = {}
        return infos

    def _observation(self) -> dict[str, np.ndarray]:
        return {STATE_KEY: self.reset_state.copy(), CELL_KEY: self.reset_cell.copy()}

    def _mirrors(self, indices: VecEnvIndices) -> list[mountain_car.MountainCarEnv | maze.MazeEnv]:
        """The single-env objects of ``indices``, their ``state`` set to the copies' current states."""
        envs = []
        for k in self._get_indices(indices):
            env = self._envs[k]
            env.state = self._states[2, k].copy()
            envs.append(env)
        return envs


class MountainCarVecEnv(NativeVecEnv):
    """``n_envs`` compiled copies of :class:`~sb3_ertsq.envs.mountain_car.MountainCarEnv` (``MountainCarEnv-v0``).

    :param n_envs: number of env copies
    :param grid: the grid of discrete(·); None: 40 x 40 over the observation bounds
    :param seed: seed of copy 0 (copy k gets ``seed + k``); the mountain car itself draws nothing
    :param render_mode: None or ``"rgb_array"``
    :param max_episode_steps: truncation length; None: 2000
    """

    env_id = mountain_car.ENV_ID
    env_class = mountain_car.MountainCarEnv
    kind = MOUNTAIN_CAR
    default_max_episode_steps = mountain_car.MAX_EPISODE_STEPS


class MazeVecEnv(NativeVecEnv):
    """``n_envs`` compiled copies of :class:`~sb3_ertsq.envs.maze.MazeEnv` (``MazeEnv-v0``).

    ``set_options({"corner": k})`` makes the next ``reset()`` start at corner k, as ``MazeEnv.reset(options=...)``.

    :param n_envs: number of env copies
    :param grid: the grid of discrete(·); None: 60 x 60 over the observation bounds
    :param seed: seed of copy 0's start corners (copy k gets ``seed + k``); None: from the OS entropy
    :param render_mode: None or ``"rgb_array"``
    :param max_episode_steps: truncation length; None: 5000
    """

    env_id = maze.ENV_ID
    env_class = maze.MazeEnv
    kind = MAZE
    default_max_episode_steps = maze.MAX_EPISODE_STEPS

    def _start_corner(self, options: dict[str, Any]) -> int:
        corner = maze.start_corner(options)
        return -1 if corner is None else corner


NATIVE_VEC_ENVS: dict[str, type[NativeVecEnv]] = {
    MountainCarVecEnv.env_id: MountainCarVecEnv,
    MazeVecEnv.env_id: MazeVecEnv,
}
