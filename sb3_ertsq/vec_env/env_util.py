"""Turning whatever env a user passes into a VecEnv with discretized observations ``{"state", "cell"}``.

- a registered id of a built-in env -> its native VecEnv (all copies stepped in compiled code);
- any other id or a gymnasium env -> :class:`~sb3_ertsq.vec_env.gym_vec_env.GymVecEnv` (the env's ``step``, then
  discrete(·) and Monitor's statistics in one compiled call);
- a gymnasium ``VectorEnv`` (``gym.make_vec``) -> :class:`~sb3_ertsq.vec_env.gym_vec_env.GymVectorVecEnv`;
- a VecEnv of Box or discrete observations -> :class:`VecDiscretizeObservation` (in-process); to discretize inside
  ``SubprocVecEnv`` workers instead, build it with ``make_vec_env(..., wrapper_class=DiscretizeObservation)``;
- a VecEnv that is already discretized -> used as it is, after checking its grid.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
from gymnasium import spaces
from gymnasium.vector import VectorEnv
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from sb3_ertsq.representation.discrete_spaces import discrete_grid, is_discrete_space
from sb3_ertsq.representation.discretize import (
    STATE_KEY,
    DiscretizeObservation,
    is_discretized_space,
)
from sb3_ertsq.representation.uniform_grid import Bounds, UniformGrid, grid_for_space
from sb3_ertsq.vec_env.vec_discretize import VecDiscretizeObservation

DEFAULT_BINS = 10


def _check_spaces(observation_space: spaces.Space, action_space: spaces.Space) -> None:
    if not isinstance(action_space, spaces.Discrete):
        raise TypeError(f"tabular algorithms need a Discrete action space, got {action_space}")
    if int(action_space.start) != 0:
        raise ValueError(
            f"tabular algorithms need a Discrete action space starting at 0 (its actions are Q-table columns), got "
            f"{action_space}; wrap the env in an ActionWrapper that adds {int(action_space.start)}"
        )
    if not (
        isinstance(observation_space, spaces.Box)
        or is_discrete_space(observation_space)
        or is_discretized_space(observation_space)
    ):
        raise TypeError(
            "tabular algorithms need a flat Box observation space, a discrete one (Discrete, MultiDiscrete, MultiBinary, "
            f"or a Tuple or Dict of them), or one discretized by sb3_ertsq's DiscretizeObservation; got {observation_space}"
        )


def _declared_bins(env: gym.Env | VectorEnv | VecEnv) -> Any:
    """The grid an env recommends through a ``default_bins`` attribute, if any."""
    if isinstance(env, VecEnv):
        # has_attr first: SB3's SubprocVecEnv worker dies on a get_attr of a missing attribute
        return env.get_attr("default_bins", indices=[0])[0] if env.has_attr("default_bins") else None
    try:
        if isinstance(env, VectorEnv):
            return env.get_attr("default_bins")[0] if hasattr(env, "get_attr") else None
        return env.get_wrapper_attr("default_bins")
    except AttributeError:
        return None


def _vec_env_grid(venv: VecEnv) -> UniformGrid | None:
    """The grid a discretized VecEnv uses: its own attribute (our wrappers, the native VecEnv) or its envs'."""
    grid = getattr(venv, "grid", None)
    if grid is None and venv.has_attr("grid"):
        grid = venv.get_attr("grid", indices=[0])[0]
    return grid if isinstance(grid, UniformGrid) else None


def resolve_grid(
    space: spaces.Space, bins: int | Sequence[int] | None, bounds: Bounds | None, env: gym.Env | VectorEnv | VecEnv | None
) -> UniformGrid:
    """The grid for ``space`` from explicit ``bins``, else the env's ``default_bins``, else 10 per dimension; a
    discrete space's own grid, one cell per value (``bins`` and ``bounds`` have nothing to choose there)."""
    if is_discrete_space(space):
        if bins is not None or bounds is not None:
            raise ValueError(
                f"the observation space {space} is discrete: the table has one row per value, so bins and bounds do "
                f"not apply; leave them out (got bins={bins!r}, bounds={bounds!r})"
            )
        return discrete_grid(space)
    if bins is None and env is not None:
        bins = _declared_bins(env)
    return grid_for_space(space, DEFAULT_BINS if bins is None else bins, bounds)


def make_discretized_vec_env(
    env: str | gym.Env | VectorEnv | VecEnv,
    bins: int | Sequence[int] | None = None,
    bounds: Bounds | None = None,
    grid: UniformGrid | None = None,
    monitor_wrapper: bool = True,
) -> tuple[VecEnv, UniformGrid]:
    """A VecEnv with observations ``{"state", "cell"}`` for ``env``, and the grid it uses.

    :param env: a registered env id, a gymnasium env, a gymnasium vector env or an SB3 VecEnv
    :param bins: cells per dimension (None: the env's ``default_bins``, else 10)
    :param bounds: ``(low, high)`` overriding the observation bounds for the grid
    :param grid: a grid to use as it is (loading and ``set_env``: the model's own grid); excludes bins/bounds
    :param monitor_wrapper: give gymnasium envs Monitor's episode statistics (for the logger) unless they have a
        ``Monitor`` of their own
    """
    if isinstance(env, str):
        from sb3_ertsq.vec_env.native import NATIVE_VEC_ENVS

        if env in NATIVE_VEC_ENVS:
            single = gym.make(env)
            if grid is None:
                grid = resolve_grid(single.observation_space, bins, bounds, single)
            single.close()
            return NATIVE_VEC_ENVS[env](n_envs=1, grid=grid), grid
        env = gym.make(env)
    if isinstance(env, VecEnv):
        _check_spaces(env.observation_space, env.action_space)
        if is_discretized_space(env.observation_space):
            env_grid = _vec_env_grid(env)
            wanted = grid
            if wanted is None and bins is not None:
                wanted = grid_for_space(env.observation_space[STATE_KEY], bins, bounds)  # type: ignore[index]
            if env_grid is None:
                if wanted is None:
                    raise ValueError(
                        "this VecEnv is discretized but does not expose its grid; pass the env undiscretized "
                        "or build it with sb3_ertsq's DiscretizeObservation"
                    )
                env_grid = wanted
            if wanted is not None and not wanted.same_as(env_grid):
                raise ValueError(f"the env discretizes with {env_grid}, but the model uses {wanted}")
            return env, env_grid
        if grid is None:
            grid = resolve_grid(env.observation_space, bins, bounds, env)
        return VecDiscretizeObservation(env, grid), grid
    return _fast_path_vec_env(env, bins, bounds, grid, monitor_wrapper)


def _fast_path_vec_env(
    env: gym.Env | VectorEnv, bins: int | Sequence[int] | None, bounds: Bounds | None, grid: UniformGrid | None,
    monitor_wrapper: bool,
) -> tuple[VecEnv, UniformGrid]:  # fmt: skip
    """The fast path's VecEnv for a gymnasium env or vector env (sb3_ertsq.vec_env.gym_vec_env), and its grid."""
    # (imported here: the fast path's VecEnvs are TransitionSources, whose module imports this one)
    from sb3_ertsq.vec_env.gym_vec_env import GymVecEnv, GymVectorVecEnv

    if isinstance(env, VectorEnv):
        _check_spaces(env.single_observation_space, env.single_action_space)
        if is_discretized_space(env.single_observation_space):
            raise TypeError("pass the vector env undiscretized: the model applies its own discrete(·)")
        if grid is None:
            grid = resolve_grid(env.single_observation_space, bins, bounds, env)
        return GymVectorVecEnv(env, grid), grid
    if not isinstance(env, gym.Env):
        raise TypeError(
            "env must be an env id, a gymnasium.Env, a gymnasium VectorEnv or an SB3 VecEnv, "
            f"got {type(env).__name__}: {env!r}"
        )
    _check_spaces(env.observation_space, env.action_space)
    if is_discretized_space(env.observation_space):
        raise TypeError("pass the env undiscretized: the model applies its own DiscretizeObservation")
    if grid is None:
        grid = resolve_grid(env.observation_space, bins, bounds, env)
    return GymVecEnv(env, grid, episode_statistics=monitor_wrapper and not _is_monitored(env)), grid


def make_dummy_vec_env(
    env: str | gym.Env, bins: int | Sequence[int] | None = None, bounds: Bounds | None = None
) -> DummyVecEnv:
    """SB3's ``DummyVecEnv([DiscretizeObservation(Monitor(env))])``: the general path, which the fast path matches.

    For comparisons (tests, benchmarks), and for users who want a real ``Monitor`` (its CSV file, its
    ``get_episode_rewards()``) without wrapping the env themselves.

    :param env: a registered env id or a gymnasium env
    :param bins: cells per dimension (None: the env's ``default_bins``, else 10)
    :param bounds: ``(low, high)`` overriding the observation bounds for the grid
    """
    single = gym.make(env) if isinstance(env, str) else env
    grid = resolve_grid(single.observation_space, bins, bounds, single)
    monitored = single if _is_monitored(single) else Monitor(single)
    wrapped = DiscretizeObservation(monitored, bins=grid.bins.tolist(), bounds=(grid.low.tolist(), grid.high.tolist()))
    return DummyVecEnv([lambda: wrapped])


def _is_monitored(env: gym.Env) -> bool:
    current: Any = env
    while isinstance(current, gym.Wrapper):
        if isinstance(current, Monitor):
            return True
        current = current.env
    return False
