"""The compiled bookkeeping of the gymnasium fast path (:mod:`sb3_ertsq.vec_env.gym_vec_env`): discrete(·), the
TransitionSource buffers and Monitor's running episode statistics, refreshed in one call per env step.

Workspaces, with n env copies and d state dimensions, cut up by :func:`workspace_views`:

- ``ints`` int64: the header ``[n, d]``, then ``bins`` (d,) of the grid, ``next_cell`` (n,), ``reset_cell`` (n,),
  ``length`` (n,) the running episode lengths, ``done_length`` (n,) the lengths of the episodes that just ended
- ``floats`` float64: ``low`` (d,) and ``high`` (d,) of the grid, ``next_state`` (n * d), ``reset_state`` (n * d),
  ``rewards`` (n,), ``ret`` (n,) the running episode returns, ``done_ret`` (n,) the returns of the episodes that
  just ended
- ``flags`` bool (3, n): ``[0]`` terminated, ``[1]`` done (terminated or truncated), ``[2]`` truncated and not
  terminated (SB3's ``"TimeLimit.truncated"``)

The kernels return -1 for an observation of the wrong size (the caller raises the error naming it).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from sb3_ertsq.representation.uniform_grid import cell_of

INTS_HEADER = 2
BAD_SHAPE = -1
# Which state rows :func:`store_state` writes: i_{t+1}, what to act from next, or both
NEXT_ROW, RESET_ROW, BOTH_ROWS = 1, 2, 3


def workspace_sizes(n_envs: int, n_dims: int) -> tuple[int, int]:
    """Lengths of ``ints`` and ``floats`` for n copies of d dimensions."""
    return INTS_HEADER + n_dims + 4 * n_envs, 2 * n_dims + 2 * n_envs * n_dims + 3 * n_envs


def workspace_views(ints: np.ndarray, floats: np.ndarray) -> dict[str, np.ndarray]:
    """The named slices of the workspaces (states reshaped to (n, d)); the layout is the module docstring's."""
    n, d = int(ints[0]), int(ints[1])
    views: dict[str, np.ndarray] = {}
    at = INTS_HEADER
    for name, size in (("bins", d), ("next_cell", n), ("reset_cell", n), ("length", n), ("done_length", n)):
        views[name], at = ints[at : at + size], at + size
    at = 0
    for name, size in (("low", d), ("high", d), ("next_state", n * d), ("reset_state", n * d)):
        views[name], at = floats[at : at + size], at + size
    for name in ("rewards", "ret", "done_ret"):
        views[name], at = floats[at : at + n], at + n
    views["next_state"] = views["next_state"].reshape(n, d)
    views["reset_state"] = views["reset_state"].reshape(n, d)
    return views


@nb.njit(cache=True, error_model="numpy", inline="always")
def _store(obs: np.ndarray, k: int, rows: int, floats: np.ndarray, ints: np.ndarray) -> int:
    """Write ``obs`` as copy k's state, and its cell, into the ``rows`` (NEXT_ROW, RESET_ROW or BOTH_ROWS)."""
    n, d = ints[0], ints[1]
    if obs.shape[0] != d:
        return BAD_SHAPE
    next_at, reset_at = 2 * d + k * d, 2 * d + n * d + k * d
    # (the state is stored first: cell_of reads it as float64, as DiscretizeObservation does)
    at = next_at if rows & NEXT_ROW else reset_at
    for j in range(d):
        x = np.float64(obs[j])
        if rows & NEXT_ROW:
            floats[next_at + j] = x
        if rows & RESET_ROW:
            floats[reset_at + j] = x
    cell = cell_of(floats[at : at + d], floats[:d], floats[d : 2 * d], ints[INTS_HEADER : INTS_HEADER + d])
    if rows & NEXT_ROW:
        ints[INTS_HEADER + d + k] = cell
    if rows & RESET_ROW:
        ints[INTS_HEADER + d + n + k] = cell
    return 0


@nb.njit(cache=True, error_model="numpy", inline="always")
def _record(
    obs: np.ndarray, reward: float, terminated: bool, truncated: bool, k: int, floats: np.ndarray, ints: np.ndarray,
    flags: np.ndarray,
) -> int:  # fmt: skip
    """Copy k's step: i_{t+1} (also what to act from next, until a reset replaces it), r, the flags, the episode
    statistics; 1 when its episode ended, 0 otherwise."""
    if _store(obs, k, BOTH_ROWS, floats, ints) == BAD_SHAPE:
        return BAD_SHAPE
    n, d = ints[0], ints[1]
    rewards_at = 2 * d + 2 * n * d
    ret_at, done_ret_at = rewards_at + n, rewards_at + 2 * n
    length_at, done_length_at = INTS_HEADER + d + 2 * n, INTS_HEADER + d + 3 * n
    floats[rewards_at + k] = reward
    # Monitor sums the episode's rewards in order, as float64
    floats[ret_at + k] += reward
    ints[length_at + k] += 1
    done = terminated or truncated
    flags[0, k] = terminated
    flags[1, k] = done
    flags[2, k] = truncated and not terminated
    if not done:
        return 0
    floats[done_ret_at + k] = floats[ret_at + k]
    ints[done_length_at + k] = ints[length_at + k]
    floats[ret_at + k] = 0.0
    ints[length_at + k] = 0
    return 1


@nb.njit(cache=True, error_model="numpy")
def record_one(
    obs: np.ndarray, reward: float, terminated: bool, truncated: bool, floats: np.ndarray, ints: np.ndarray,
    flags: np.ndarray,
) -> int:  # fmt: skip
    """:func:`_record` of a single env (copy 0)."""
    return _record(obs, reward, terminated, truncated, 0, floats, ints, flags)


@nb.njit(cache=True, error_model="numpy")
def record_all(
    obs: np.ndarray, rewards: np.ndarray, terminations: np.ndarray, truncations: np.ndarray, floats: np.ndarray,
    ints: np.ndarray, flags: np.ndarray,
) -> int:  # fmt: skip
    """:func:`_record` of every copy of a vector env (``obs`` (n, d)); the number of episodes that ended."""
    if obs.shape[0] != ints[0]:
        return BAD_SHAPE
    n_done = 0
    for k in range(obs.shape[0]):
        done = _record(obs[k], rewards[k], terminations[k], truncations[k], k, floats, ints, flags)
        if done == BAD_SHAPE:
            return BAD_SHAPE
        n_done += done
    return n_done


@nb.njit(cache=True, error_model="numpy")
def store_state(obs: np.ndarray, k: int, rows: int, floats: np.ndarray, ints: np.ndarray) -> int:
    """Copy k's terminal observation (``rows=1``) or first observation of its next episode (``rows=2``)."""
    return _store(obs, k, rows, floats, ints)


@nb.njit(cache=True, error_model="numpy")
def start_episode(k: int, floats: np.ndarray, ints: np.ndarray) -> None:
    """Forget copy k's running episode (a reset that Monitor would also start afresh from)."""
    n, d = ints[0], ints[1]
    floats[2 * d + 2 * n * d + n + k] = 0.0
    ints[INTS_HEADER + d + 2 * n + k] = 0
