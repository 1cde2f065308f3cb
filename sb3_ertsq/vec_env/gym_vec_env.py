"""The fast path of gymnasium envs through ``learn()``: a VecEnv that is also a :class:`TransitionSource`.

``DummyVecEnv(DiscretizeObservation(Monitor(env)))`` spends more time in Python than CartPole spends in its own
``step`` (docs/benchmarks.md). :class:`GymVecEnv` (one ``gym.Env``) and :class:`GymVectorVecEnv` (a gymnasium
``VectorEnv``, as ``gym.make_vec`` builds) call the env's ``step`` directly and do the rest — discrete(·), the
TransitionSource buffers, Monitor's episode statistics — in one compiled call (:mod:`sb3_ertsq.vec_env.gym_kernels`).
They give the observations, rewards, dones and infos of that DummyVecEnv stack (Monitor's ``"episode"``,
``"terminal_observation"``, ``"TimeLimit.truncated"``), with rewards in float64 where DummyVecEnv rounds them to
float32, and they are complete SB3 VecEnvs (``get_attr``, ``env_method``, ``render``, ``seed``, ...).
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numba as nb
import numpy as np
from gymnasium.vector import AsyncVectorEnv, AutoresetMode, SyncVectorEnv, VectorEnv
from stable_baselines3.common.env_util import is_wrapped
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvObs, VecEnvStepReturn

from sb3_ertsq.representation.discrete_spaces import is_discrete_space, observation_point, point_writer
from sb3_ertsq.representation.discretize import (
    CELL_KEY,
    STATE_KEY,
    DiscretizeObservation,
    discretized_space,
    state_space_of,
)
from sb3_ertsq.representation.uniform_grid import UniformGrid
from sb3_ertsq.vec_env.gym_kernels import (
    BAD_SHAPE,
    INTS_HEADER,
    NEXT_ROW,
    RESET_ROW,
    record_all,
    record_one,
    start_episode,
    store_state,
    workspace_sizes,
    workspace_views,
)
from sb3_ertsq.vec_env.transitions import TransitionSource

# The wrappers whose job these VecEnvs do, for env_is_wrapped (evaluate_policy then trusts their "episode" infos).
EMULATED_WRAPPERS: tuple[type, ...] = (DiscretizeObservation, Monitor)


class _GymTransitions(VecEnv, TransitionSource):
    """What both fast-path VecEnvs share: the workspaces, the episode infos and the VecEnv plumbing.

    :param n_envs: number of env copies
    :param env_space: the observation space of one copy (a flat Box, or a discrete space)
    :param action_space: the Discrete action space of one copy
    :param grid: the grid of discrete(·)
    :param episode_statistics: write Monitor's ``"episode"`` into the infos of ended episodes
    :param spec: the gymnasium spec of a copy (its id and time limit, for messages and the default budget)
    """

    env_id: str | None
    max_episode_steps: int | None

    def __init__(
        self,
        n_envs: int,
        env_space: gym.spaces.Space,
        action_space: gym.spaces.Space,
        grid: UniformGrid,
        episode_statistics: bool,
        spec: Any,
    ) -> None:
        state_space = state_space_of(env_space)
        n_dims = int(np.prod(state_space.shape))
        if grid.n_dims != n_dims:
            raise ValueError(f"grid {grid} has {grid.n_dims} dimensions but the observations have {n_dims}")
        self.grid = grid
        self.env_observation_space = env_space  # the space beneath discrete(·)
        self._discrete = is_discrete_space(env_space)
        self.episode_statistics = episode_statistics
        self.env_id = getattr(spec, "id", None)
        limit = getattr(spec, "max_episode_steps", None)
        self.max_episode_steps = int(limit) if limit else None
        n_ints, n_floats = workspace_sizes(n_envs, n_dims)
        self._ints = np.zeros(n_ints, dtype=np.int64)
        self._ints[:INTS_HEADER] = (n_envs, n_dims)
        self._floats = np.zeros(n_floats, dtype=np.float64)
        self._flags = np.zeros((3, n_envs), dtype=np.bool_)
        self._bind_views()
        self._views["bins"][:], self._views["low"][:], self._views["high"][:] = grid.bins, grid.low, grid.high
        self.n_envs, self.n_dims = n_envs, n_dims
        self._quiet_infos: list[dict[str, Any]] = [{} for _ in range(n_envs)]
        self.infos = self._quiet_infos
        self._needs_reset = True
        self._actions: Any = None
        # Monitor's clock: "t" of an episode is the time since creation.
        self._t_start = time.time()
        VecEnv.__init__(self, n_envs, discretized_space(state_space, grid), action_space)

    def _bind_views(self) -> None:
        """Point the TransitionSource buffers at their slices of the workspaces."""
        self._views = workspace_views(self._ints, self._floats)
        for name in ("next_state", "next_cell", "reset_state", "reset_cell", "rewards"):
            setattr(self, name, self._views[name])
        self.terminated, self.dones = self._flags[0], self._flags[1]

    def __getstate__(self) -> dict[str, Any]:
        # Views do not survive pickling (each would become its own array): keep the workspaces only.
        state = self.__dict__.copy()
        for name in ("_views", "next_state", "next_cell", "reset_state", "reset_cell", "rewards", "terminated", "dones"):
            del state[name]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._bind_views()

    # ---- shared bookkeeping ---------------------------------------------------------------------------------
    def _as_state(self, obs: Any) -> np.ndarray:
        """The point i_t of one copy's observation (float64, (d,)): a Box's values, or a discrete space's."""
        if self._discrete:
            return observation_point(self.env_observation_space, obs)
        return np.asarray(obs, dtype=np.float64).ravel()

    def _store(self, obs: Any, k: int, rows: int) -> None:
        state = self._as_state(obs)
        if store_state(state, k, rows, self._floats, self._ints) == BAD_SHAPE:
            raise self._shape_error(obs)

    def _start(self, obs: Any, k: int) -> None:
        """Copy k begins an episode from ``obs``."""
        self._store(obs, k, RESET_ROW)
        start_episode(k, self._floats, self._ints)

    def _shape_error(self, obs: Any) -> ValueError:
        return ValueError(
            f"{self.env_id or 'the env'} returned the observation {obs!r} of shape {np.shape(obs)}; its observation "
            f"space {self.observation_space[STATE_KEY]} has {self.n_dims} values per env copy"  # type: ignore[index]
        )

    def _end_episode(self, info: dict[str, Any], k: int, elapsed: float) -> dict[str, Any]:
        """``info`` of copy k's ended episode, with the keys that DummyVecEnv(Monitor(...)) adds."""
        if self.episode_statistics:
            info["episode"] = {
                "r": round(float(self._views["done_ret"][k]), 6),
                "l": int(self._views["done_length"][k]),
                "t": elapsed,
            }
        info["TimeLimit.truncated"] = bool(self._flags[2, k])
        info["terminal_observation"] = {STATE_KEY: self.next_state[k].copy(), CELL_KEY: int(self.next_cell[k])}
        return info

    def _elapsed(self) -> float:
        return round(time.time() - self._t_start, 6)

    def _reset_needed(self) -> RuntimeError:
        return RuntimeError("Tried to step environment that needs reset: call reset() first")

    def _observation(self) -> dict[str, np.ndarray]:
        return {STATE_KEY: self.reset_state.copy(), CELL_KEY: self.reset_cell.copy()}

    # ---- the VecEnv API -------------------------------------------------------------------------------------
    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() called without a pending step_async(actions)")
        actions, self._actions = self._actions, None
        self.step_transitions(actions)
        # DummyVecEnv marks every step's info, not only episode ends; the returned dicts are the caller's own.
        infos = [{"TimeLimit.truncated": False, **info} for info in self.infos]
        return self._observation(), self.rewards.copy(), self.dones.copy(), infos

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        # True for the wrappers whose job this VecEnv does (Monitor's statistics, discrete(·)), else the envs' own.
        emulated = any(issubclass(kind, wrapper_class) for kind in EMULATED_WRAPPERS)
        return [emulated or wrapped for wrapped in self._envs_wrapped(wrapper_class, indices)]

    def _envs_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices) -> list[bool]:
        raise NotImplementedError

    def get_images(self) -> Sequence[np.ndarray | None]:
        if self.render_mode != "rgb_array":
            warnings.warn(
                f"The render mode is {self.render_mode}, but this method assumes it is `rgb_array` to obtain images.",
                stacklevel=2,
            )
            return [None for _ in range(self.num_envs)]
        return self._images()

    def _images(self) -> list[Any]:
        raise NotImplementedError


class GymVecEnv(_GymTransitions):
    """One gymnasium env as an SB3 VecEnv with discretized observations ``{"state": (1, d), "cell": (1,)}``, stepped
    on the fast path: ``env.step`` then one compiled call.

    It behaves as ``DummyVecEnv([lambda: DiscretizeObservation(Monitor(env))])``: ``seed(s)`` seeds the env at the
    next ``reset()``, an ended episode is reset at once (its info carries ``"terminal_observation"``,
    ``"TimeLimit.truncated"`` and, unless the env is already wrapped in ``Monitor``, Monitor's ``"episode"``), and
    ``get_attr``/``set_attr``/``env_method`` reach the env through its wrappers. The env's own info dict is passed
    on every step.

    :param env: the gymnasium env (flat Box or discrete observations, Discrete actions)
    :param grid: the grid of discrete(·)
    :param episode_statistics: write Monitor's ``"episode"`` infos (False when the env has its own ``Monitor``)
    """

    def __init__(self, env: gym.Env, grid: UniformGrid, episode_statistics: bool = True) -> None:
        self.env = env
        space = env.observation_space
        super().__init__(1, space, env.action_space, grid, episode_statistics, env.spec)
        self._env_step = env.step
        # The step's infos: one list whose dict is the env's own, replaced on every step (no new list to announce).
        self.infos = [{}]
        # a discrete space's values are written into one float64 point, which takes the same compiled call
        self._write = None if isinstance(space, gym.spaces.Box) else point_writer(space, np.zeros(self.n_dims))
        self._record = self._record_entry_point(
            space if isinstance(space, gym.spaces.Box) else gym.spaces.Box(-np.inf, np.inf, (self.n_dims,), np.float64)
        )

    def _record_entry_point(self, space: gym.spaces.Box) -> Any:
        """:func:`record_one` compiled for observations of the space's dtype, entered without numba's type dispatch
        (~0.3 µs a step); any other observation raises TypeError there and takes the converting path."""
        array = nb.types.Array(nb.from_dtype(space.dtype), 1, "A")  # type: ignore[call-overload,arg-type]
        flags = nb.typeof(self._flags)
        ints, floats = nb.typeof(self._ints), nb.typeof(self._floats)
        return record_one.compile((array, nb.float64, nb.boolean, nb.boolean, floats, ints, flags))

    def step_transitions(self, actions: np.ndarray) -> int:
        """Step the env with ``actions[0]``, refresh the buffers, return 1 when its episode ended, else 0."""
        if self._needs_reset:
            raise self._reset_needed()
        obs, reward, terminated, truncated, info = self._env_step(actions[0])
        point = obs if self._write is None else self._written(obs)
        if type(reward) is int:  # (the toy-text envs' rewards: the compiled entry takes a float only)
            reward = float(reward)
        try:
            done = self._record(point, reward, terminated, truncated, self._floats, self._ints, self._flags)
        except TypeError:
            done = self._record_converted(obs, reward, terminated, truncated)
        self.infos[0] = info
        if done:
            if done == BAD_SHAPE:
                raise self._shape_error(obs)
            self._end_episode(info, 0, self._elapsed())
            obs, self.reset_infos[0] = self.env.reset()
            self._store(obs, 0, RESET_ROW)
        return done

    def _written(self, obs: Any) -> Any:
        """A discrete space's observation written into the float64 point (None where it is not one: the converting
        path then says what is wrong)."""
        assert self._write is not None
        try:
            return self._write(obs)
        except (TypeError, ValueError):
            return None

    def _record_converted(self, obs: Any, reward: Any, terminated: Any, truncated: Any) -> int:
        """The step of an observation not of the space's dtype (or not an array), or of an unusual reward type."""
        try:
            reward = float(reward)
        except (TypeError, ValueError):
            raise TypeError(f"{self.env_id or 'the env'} returned the reward {reward!r}, which is not a number") from None
        state = self._as_state(obs)
        return int(record_one(state, reward, bool(terminated), bool(truncated), self._floats, self._ints, self._flags))

    def reset(self) -> VecEnvObs:
        maybe_options = {"options": self._options[0]} if self._options[0] else {}
        obs, self.reset_infos[0] = self.env.reset(seed=self._seeds[0], **maybe_options)
        self._start(obs, 0)
        self._reset_seeds()
        self._reset_options()
        self._needs_reset = False
        return self._observation()

    def close(self) -> None:
        self.env.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [self.env.get_wrapper_attr(attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        for _ in self._get_indices(indices):
            setattr(self.env, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        return [self.env.get_wrapper_attr(method_name)(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def _envs_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices) -> list[bool]:
        return [is_wrapped(self.env, wrapper_class) for _ in self._get_indices(indices)]

    def _images(self) -> list[Any]:
        return [self.env.render()]


def _copy_info(infos: dict[str, Any], k: int) -> dict[str, Any]:
    """Copy k's info out of a gymnasium vector env's batched infos (values with ``"_<key>"`` masks)."""
    info: dict[str, Any] = {}
    for key, value in infos.items():
        if key.startswith("_"):
            continue
        mask = infos.get(f"_{key}")
        if mask is not None and not mask[k]:
            continue
        info[key] = _copy_info(value, k) if isinstance(value, dict) else value[k]
    return info


class GymVectorVecEnv(_GymTransitions):
    """A gymnasium ``VectorEnv`` (``gym.make_vec``) as an SB3 VecEnv with discretized observations, stepped on the
    fast path: ``vector_env.step`` then one compiled call for all copies.

    SB3 resets an ended copy within the step that ended it. A vector env in ``SAME_STEP`` autoreset mode does
    that itself (the terminal observation comes from ``infos["final_obs"]``); in ``NEXT_STEP`` (gymnasium's default)
    and ``DISABLED`` mode the ended copies are reset at once with ``reset(options={"reset_mask": ...})``, so no
    step is ever spent on a reset, which needs gymnasium's ``SyncVectorEnv`` or ``AsyncVectorEnv``. ``seed(s)``
    seeds copy k with ``s + k`` at the next ``reset()``, as DummyVecEnv does; infos are ``{}`` except for ended
    copies, whose info is the copy's own (unbatched) plus the keys that DummyVecEnv(Monitor(...)) adds.

    :param vector_env: the gymnasium vector env (flat Box, Discrete or MultiDiscrete observations, Discrete actions
        per copy)
    :param grid: the grid of discrete(·)
    """

    def __init__(self, vector_env: VectorEnv, grid: UniformGrid) -> None:
        space, action_space = vector_env.single_observation_space, vector_env.single_action_space
        if not isinstance(space, (gym.spaces.Box, gym.spaces.Discrete, gym.spaces.MultiDiscrete)):
            raise TypeError(
                f"a gymnasium vector env's observations must be a flat Box, Discrete or MultiDiscrete space per copy, "
                f"got {space}; pass the env itself, or an SB3 VecEnv of it"
            )
        mode = vector_env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
        self.autoreset_mode = mode if isinstance(mode, AutoresetMode) else AutoresetMode(mode)
        base = vector_env.unwrapped
        if self.autoreset_mode != AutoresetMode.SAME_STEP and not isinstance(base, (SyncVectorEnv, AsyncVectorEnv)):
            raise ValueError(
                f"{type(base).__name__} autoresets in {self.autoreset_mode.name} mode and cannot reset single copies, "
                "but SB3 resets an ended copy within the same step; build it with "
                "gym.make_vec(id, n, vectorization_mode='sync') (or 'async'), or use a vector env in SAME_STEP mode"
            )
        self.vector_env = vector_env
        spec = getattr(vector_env, "spec", None)
        super().__init__(vector_env.num_envs, space, action_space, grid, True, spec)

    def step_transitions(self, actions: np.ndarray) -> int:
        """Step every copy with ``actions`` (int64 (n,)), refresh the buffers, return how many episodes ended."""
        if self._needs_reset:
            raise self._reset_needed()
        obs, rewards, terminations, truncations, infos = self.vector_env.step(actions)
        if type(obs) is not np.ndarray or self._discrete:
            obs = np.asarray(obs, dtype=np.float64)
        n_done = record_all(
            obs.reshape(self.n_envs, -1), np.asarray(rewards, dtype=np.float64), terminations, truncations,
            self._floats, self._ints, self._flags,
        )  # fmt: skip
        if n_done == BAD_SHAPE:
            raise self._shape_error(obs)
        if n_done:
            self.infos = self._end_episodes(infos)
        else:
            # The same list of empty dicts while nobody has changed it (as NativeVecEnv does).
            quiet = self._quiet_infos
            if len(quiet) != self.n_envs or any(quiet):
                quiet = self._quiet_infos = [{} for _ in range(self.n_envs)]
            self.infos = quiet
        return n_done

    def _end_episodes(self, infos: dict[str, Any]) -> list[dict[str, Any]]:
        """The step's infos (``{}`` but for ended copies), after resetting the ended copies if the env did not."""
        elapsed = self._elapsed()
        ended = np.flatnonzero(self.dones).tolist()
        same_step = self.autoreset_mode == AutoresetMode.SAME_STEP
        step_infos: list[dict[str, Any]] = [{} for _ in range(self.n_envs)]
        for k in ended:
            if same_step:
                # the observation returned is already the next episode's first; the terminal one is in the infos
                self._store(infos["final_obs"][k], k, NEXT_ROW)
                info = _copy_info(infos.get("final_info", {}), k)
                self.reset_infos[k] = {
                    key: value for key, value in _copy_info(infos, k).items() if not key.startswith("final_")
                }
            else:
                info = _copy_info(infos, k)
            step_infos[k] = self._end_episode(info, k, elapsed)
        if not same_step:
            obs, reset_infos = self.vector_env.reset(options={"reset_mask": self.dones.copy()})
            for k in ended:
                self._store(obs[k], k, RESET_ROW)
                self.reset_infos[k] = _copy_info(reset_infos, k)
        return step_infos

    def reset(self) -> VecEnvObs:
        seeds = None if all(seed is None for seed in self._seeds) else list(self._seeds)
        options = self._options[0]
        if any(other != options for other in self._options):
            raise ValueError(f"a gymnasium vector env takes one set of reset options for all copies, got {self._options}")
        # (gymnasium's vector envs take one seed per copy; the annotation says int only)
        obs, infos = self.vector_env.reset(seed=seeds, options=dict(options) if options else None)  # type: ignore[arg-type]
        for k in range(self.n_envs):
            self._start(obs[k], k)
            self.reset_infos[k] = _copy_info(infos, k)
        self._reset_seeds()
        self._reset_options()
        self._needs_reset = False
        return self._observation()

    def close(self) -> None:
        self.vector_env.close()

    def _all(self, attr_name: str) -> list[Any]:
        getter = getattr(self.vector_env, "get_attr", None)
        if getter is None:
            return [getattr(self.vector_env, attr_name)] * self.n_envs
        return list(getter(attr_name))

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        values = self._all(attr_name)
        return [values[k] for k in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        chosen = list(self._get_indices(indices))
        if chosen != list(range(self.n_envs)):
            raise ValueError(f"a gymnasium vector env sets an attribute on all its copies at once, not on {chosen}")
        self.vector_env.set_attr(attr_name, value)  # type: ignore[attr-defined]

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        results = list(self.vector_env.call(method_name, *method_args, **method_kwargs))  # type: ignore[attr-defined]
        return [results[k] for k in self._get_indices(indices)]

    def _envs_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices) -> list[bool]:
        envs = getattr(self.vector_env.unwrapped, "envs", None)
        return [envs is not None and is_wrapped(envs[k], wrapper_class) for k in self._get_indices(indices)]

    def _images(self) -> list[Any]:
        return list(self.vector_env.render())  # type: ignore[arg-type]
