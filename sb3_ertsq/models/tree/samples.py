"""Storing a sample in the tree model (Algorithm 3, steps 1-4): the FIFO ring of samples, each (leaf, action)'s list
of them and the sums of eqs. 5-6 over it, kept exact under evictions.
"""

from __future__ import annotations

from typing import Any

import numba as nb
import numpy as np

from sb3_ertsq.models.tree.kernels import descend
from sb3_ertsq.models.tree.layout import (
    BOX_LOW,
    COUNT,
    DELTA_SCALE,
    N_INSERTS,
    RING_POS,
    RING_SIZE,
    S_ACTION,
    S_LEAF,
    S_NEXT,
    S_PREV,
    S_STATE,
    SUM_DELTA,
    box_high_col,
    evictions_col,
    head_col,
    s_delta_col,
    s_reward_col,
    s_terminal_col,
    sum_delta_sq_col,
    sum_reward_col,
    sum_reward_sq_col,
    sum_terminal_col,
)


@nb.njit(cache=True, error_model="numpy", inline="always")
def _link(node_int: np.ndarray, sample_int: np.ndarray, n_actions: int, leaf: int, action: int, slot: int) -> None:
    """Push ``slot`` at the head of the list of (leaf, action)."""
    column = head_col(n_actions) + action
    head = node_int[leaf, column]
    sample_int[slot, S_LEAF] = leaf
    sample_int[slot, S_ACTION] = action
    sample_int[slot, S_PREV] = -1
    sample_int[slot, S_NEXT] = head
    if head >= 0:
        sample_int[head, S_PREV] = slot
    node_int[leaf, column] = slot


@nb.njit(cache=True, error_model="numpy", inline="always")
def _unlink(node_int: np.ndarray, sample_int: np.ndarray, n_actions: int, slot: int) -> None:
    """Take ``slot`` out of the list of its (leaf, action)."""
    prev, nxt = sample_int[slot, S_PREV], sample_int[slot, S_NEXT]
    if prev >= 0:
        sample_int[prev, S_NEXT] = nxt
    else:
        node_int[sample_int[slot, S_LEAF], head_col(n_actions) + sample_int[slot, S_ACTION]] = nxt
    if nxt >= 0:
        sample_int[nxt, S_PREV] = prev


@nb.njit(cache=True, error_model="numpy", inline="always")
def _accumulate(leaf_stats: np.ndarray, leaf: int, action: int, sample_float: np.ndarray, slot: int, sign: float) -> None:
    """Add (``sign`` = 1) or subtract (-1) the terms of eq. 5-6 of sample ``slot`` to the sums of (leaf, action)."""
    n_dims = (leaf_stats.shape[2] - 4) // 2
    leaf_stats[leaf, action, COUNT] += sign
    for d in range(n_dims):
        delta = sample_float[slot, s_delta_col(n_dims) + d]
        leaf_stats[leaf, action, SUM_DELTA + d] += sign * delta
        leaf_stats[leaf, action, sum_delta_sq_col(n_dims) + d] += sign * (delta * delta)
    reward = sample_float[slot, s_reward_col(n_dims)]
    leaf_stats[leaf, action, sum_reward_col(n_dims)] += sign * reward
    leaf_stats[leaf, action, sum_reward_sq_col(n_dims)] += sign * (reward * reward)
    leaf_stats[leaf, action, sum_terminal_col(n_dims)] += sign * sample_float[slot, s_terminal_col(n_dims)]


@nb.njit(cache=True, error_model="numpy", inline="always")
def _recompute(
    node_int: np.ndarray, leaf_stats: np.ndarray, sample_int: np.ndarray, sample_float: np.ndarray, leaf: int, action: int
) -> None:
    """The sums of (leaf, action) summed afresh from its stored samples."""
    n_actions = leaf_stats.shape[1]
    node_int[leaf, evictions_col(n_actions) + action] = 0
    for c in range(leaf_stats.shape[2]):
        leaf_stats[leaf, action, c] = 0.0
    member = node_int[leaf, head_col(n_actions) + action]
    while member >= 0:
        _accumulate(leaf_stats, leaf, action, sample_float, member, 1.0)
        member = sample_int[member, S_NEXT]


@nb.njit(cache=True, error_model="numpy")
def tree_add_sample(tree: Any, state: np.ndarray, action: int, next_state: np.ndarray, reward: float, terminal: bool) -> int:
    """Store one sample in its leaf, dropping the ring's oldest when ``memory`` are stored; returns the leaf.

    The first half of :func:`tree_insert` (no split check), O(depth + d). ``state``/``next_state`` must be finite.
    """
    node_int, node_float, leaf_stats = tree.node_int, tree.node_float, tree.leaf_stats
    sample_int, sample_float, meta, params = tree.sample_int, tree.sample_float, tree.meta, tree.params
    n_actions = leaf_stats.shape[1]
    n_dims = state.shape[0]
    memory = sample_int.shape[0]
    slot = meta[RING_POS]
    if meta[RING_SIZE] < memory:
        meta[RING_SIZE] += 1
    else:
        # the ring is full: its oldest sample leaves the list and the sums of eq. 5-6 of its (leaf, action)
        old_leaf, old_action = sample_int[slot, S_LEAF], sample_int[slot, S_ACTION]
        _unlink(node_int, sample_int, n_actions, slot)
        _accumulate(leaf_stats, old_leaf, old_action, sample_float, slot, -1.0)
        # subtractions accumulate rounding error: recompute after as many evictions as samples remain (amortized O(1))
        column = evictions_col(n_actions) + old_action
        node_int[old_leaf, column] += 1
        if node_int[old_leaf, column] >= leaf_stats[old_leaf, old_action, COUNT]:
            _recompute(node_int, leaf_stats, sample_int, sample_float, old_leaf, old_action)
    # i_t clipped into the root box (NaN goes to low), eq. 4's Δi in units of delta_scale, r, terminal
    for d in range(n_dims):
        sample_float[slot, S_STATE + d] = min(
            node_float[0, box_high_col(n_dims) + d], max(node_float[0, BOX_LOW + d], state[d])
        )
        sample_float[slot, s_delta_col(n_dims) + d] = (next_state[d] - state[d]) / params[DELTA_SCALE + d]
    sample_float[slot, s_reward_col(n_dims)] = reward
    sample_float[slot, s_terminal_col(n_dims)] = 1.0 if terminal else 0.0
    # Algorithm 3 steps 1-3: drop it to its leaf (the stored, clipped state), N_a and the sums of eq. 5-6
    leaf = descend(node_int, node_float, 0, sample_float[slot, S_STATE : S_STATE + n_dims])
    _link(node_int, sample_int, n_actions, leaf, action, slot)
    _accumulate(leaf_stats, leaf, action, sample_float, slot, 1.0)
    meta[RING_POS] = slot + 1 if slot + 1 < memory else 0
    meta[N_INSERTS] += 1
    return leaf
