"""The batch kernels of the native VecEnv: every copy of a built-in env stepped, discretized and monitored in one call.

Built on the single envs' own step functions (:mod:`sb3_ertsq.envs.dynamics`), so a copy's trajectory is the
gymnasium env's. Workspaces, with n copies and d state dimensions, cut up by :func:`workspace_views` into

- ``ints`` int64: the header ``[kind, max_steps, n, d]``, then ``bins`` (d,) of the grid, ``next_cell`` (n,)
  s_{t+1} = discrete(i_{t+1}), ``reset_cell`` (n,) the cell to act from next, ``length`` (n,) the running episode
  lengths, ``done_length`` (n,) the lengths of the episodes that just ended, ``rng`` (n * 4,) one xoshiro256**
  state per copy (:mod:`sb3_ertsq.core.rng`)
- ``floats`` float64: ``low`` (d,) and ``high`` (d,) of the grid, ``states`` (3, n, d) with ``[0]`` i_{t+1} (the
  terminal observation where an episode ended), ``[1]`` the state to act from next and ``[2]`` the copies' current
  state, ``rewards`` (n,) of the step, ``ret`` (n,) the running episode returns, ``done_ret`` (n,) the returns of
  the episodes that just ended
- ``flags`` bool (3, n): ``[0]`` terminated, ``[1]`` done (terminated or truncated), ``[2]`` truncated and not
  terminated (SB3's ``"TimeLimit.truncated"``)
"""

from __future__ import annotations

from typing import Any

import numba as nb
import numpy as np

from sb3_ertsq.core.rng import RNG_STATE_SIZE
from sb3_ertsq.envs.dynamics import MAZE, maze_step, mountain_car_step, start_episode
from sb3_ertsq.representation.uniform_grid import cell_of

# Every array argument costs numba's dispatcher ~60 ns and every reshape ~30 ns, so the kernels take three flat
# workspaces (module docstring) cut up by 1-D slices, with a single reshape for the states.
INTS_HEADER = 4  # kind, max_steps, n, d


def workspace_sizes(n_envs: int, n_dims: int) -> tuple[int, int]:
    """Lengths of the ``ints`` and ``floats`` workspaces for ``n_envs`` copies of ``n_dims`` dimensions."""
    return INTS_HEADER + n_dims + (4 + RNG_STATE_SIZE) * n_envs, 2 * n_dims + 3 * n_envs * n_dims + 3 * n_envs


@nb.njit(cache=True, inline="always")
def workspace_views(ints: np.ndarray, floats: np.ndarray) -> tuple[np.ndarray, ...]:
    """Views of the workspaces, in the order of the module docstring (also used from Python)."""
    n, d = ints[2], ints[3]
    i = INTS_HEADER + d
    f = 2 * d + 3 * n * d
    return (
        ints[INTS_HEADER:i],
        ints[i : i + n],
        ints[i + n : i + 2 * n],
        ints[i + 2 * n : i + 3 * n],
        ints[i + 3 * n : i + 4 * n],
        ints[i + 4 * n : i + (4 + RNG_STATE_SIZE) * n],
        floats[:d],
        floats[d : 2 * d],
        floats[2 * d : f].reshape((3, n, d)),
        floats[f : f + n],
        floats[f + n : f + 2 * n],
        floats[f + 2 * n : f + 3 * n],
    )


@nb.njit(cache=True, error_model="numpy")
def vec_reset(corners: np.ndarray, ints: np.ndarray, floats: np.ndarray) -> None:
    """Start a new episode in every copy k, at ``corners[k]`` or (if < 0) where the env draws it from its rng."""
    bins, next_cell, reset_cell, length, _, rng, low, high, states, _, ret, _ = workspace_views(ints, floats)
    for k in range(corners.shape[0]):
        state = states[2, k]
        start_episode(ints[0], state, rng[RNG_STATE_SIZE * k : RNG_STATE_SIZE * (k + 1)], corners[k])
        for j in range(state.shape[0]):
            states[0, k, j] = states[1, k, j] = state[j]
        ret[k] = 0.0
        length[k] = 0
        next_cell[k] = reset_cell[k] = cell_of(state, low, high, bins)


@nb.njit(cache=True, error_model="numpy")
def vec_step(actions: np.ndarray, ints: np.ndarray, floats: np.ndarray, flags: np.ndarray) -> int:
    """Step every copy, keep Monitor's episode statistics, auto-reset ended copies; returns how many episodes ended.

    Episode bookkeeping as ``Monitor(TimeLimit(env, max_steps))``: a copy is truncated when it reaches
    ``max_steps`` steps without terminating. Workspace layout in the module docstring.
    """
    return step_copies(actions, flags, ints[0], ints[1], workspace_views(ints, floats))


@nb.njit(cache=True, error_model="numpy", inline="always")
def step_copies(actions: np.ndarray, flags: np.ndarray, kind: int, max_steps: int, views: Any) -> int:
    """:func:`vec_step` on the workspaces already cut up (``views``: :func:`workspace_views`'s tuple), for a loop
    of many steps: ``learn_chunk`` cuts them up once, from borrowed workspaces (:mod:`sb3_ertsq.core.borrow`)."""
    bins, next_cell, reset_cell, length, done_length, rng, low, high, states, rewards, ret, done_ret = views
    n_done = 0
    for k in range(actions.shape[0]):
        state = states[2, k]
        if kind == MAZE:
            reward, terminated = maze_step(state, actions[k])
        else:
            reward, terminated = mountain_car_step(state, actions[k])
        rewards[k] = reward
        ret[k] += reward
        length[k] += 1
        truncated = not terminated and length[k] >= max_steps
        flags[0, k] = terminated
        flags[1, k] = terminated or truncated
        flags[2, k] = truncated
        # Element loops rather than slice assignments: cheaper on this per-step path.
        for j in range(state.shape[0]):
            states[0, k, j] = state[j]
        next_cell[k] = cell_of(state, low, high, bins)
        if terminated or truncated:
            n_done += 1
            done_ret[k], done_length[k] = ret[k], length[k]
            ret[k], length[k] = 0.0, 0
            start_episode(kind, state, rng[RNG_STATE_SIZE * k : RNG_STATE_SIZE * (k + 1)], -1)
            reset_cell[k] = cell_of(state, low, high, bins)
        else:
            reset_cell[k] = next_cell[k]
        for j in range(state.shape[0]):
            states[1, k, j] = state[j]
    return n_done
