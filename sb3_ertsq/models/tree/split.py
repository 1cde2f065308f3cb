"""Splitting a leaf of the tree model (section 3.2, Algorithm 3 steps 5-19): the split conditions (1 and (2 or 3), and
our condition 4), the classification of Fig. 4, the candidate values (eqs. 7, 19, 20) and their scores (eqs. 8-11),
the split itself; and Update-TreeModel, a sample stored then its leaf split when the conditions hold.
"""

from __future__ import annotations

import math
from typing import Any

import numba as nb
import numpy as np

from sb3_ertsq.models.tree.layout import (
    AOM,
    BOX_LOW,
    C_DIM,
    C_RANGE,
    C_SCORE,
    C_VALID,
    C_VALUE,
    COUNT,
    DEPTH,
    LEFT,
    MAX_DEPTH,
    MOR,
    N_CANDIDATE_COLUMNS,
    N_LEAVES,
    N_NODES,
    N_SPLIT,
    N_TH,
    PARENT,
    RIGHT,
    S_NEXT,
    S_STATE,
    SIGMA2_RTH,
    SIGMA2_STH,
    SPLIT_DIM,
    SPLIT_RULE,
    SPLIT_VALUE,
    SUM_DELTA,
    box_high_col,
    evictions_col,
    head_col,
    s_delta_col,
    s_reward_col,
    s_terminal_col,
    sigma2_tth_col,
    sum_delta_sq_col,
    sum_reward_col,
    sum_reward_sq_col,
    sum_terminal_col,
)
from sb3_ertsq.models.tree.samples import _accumulate, _link, tree_add_sample


@nb.njit(cache=True, error_model="numpy")
def _variance(total: float, total_sq: float, n: float) -> float:
    """eq. 6 with the square: E[x²] - E[x]², tiny negatives from rounding clipped to 0."""
    mean = total / n
    return max(total_sq / n - mean * mean, 0.0)


@nb.njit(cache=True, error_model="numpy")
def tree_split_key(leaf_stats: np.ndarray, params: np.ndarray, leaf: int, action: int) -> int:
    """Whether (leaf, action) asks for a split, condition 1 and (2 or 3 or 4): the classification key of Fig. 4, or -1.

    The key is d_max when condition 2 holds (classify by Δi_{d_max}), d when only condition 3 holds (by reward),
    d + 1 when only our condition 4 holds (by the terminal flag: its variance p(1 - p) > σ²_tth; inf turns it off).
    """
    n_dims = (leaf_stats.shape[2] - 4) // 2
    n = leaf_stats[leaf, action, COUNT]
    # condition 1: N_a > N_th (strict)
    if not (n > params[N_TH] and n > 0.0):
        return -1
    # condition 2: the dimension of maximum σ²_d, if it exceeds σ²_sth (ties -> lower d)
    best_dim, best_var = -1, params[SIGMA2_STH]
    for d in range(n_dims):
        var = _variance(leaf_stats[leaf, action, SUM_DELTA + d], leaf_stats[leaf, action, sum_delta_sq_col(n_dims) + d], n)
        if var > best_var:
            best_dim, best_var = d, var
    if best_dim >= 0:
        return best_dim
    # condition 3: σ²_r > σ²_rth
    reward_var = _variance(
        leaf_stats[leaf, action, sum_reward_col(n_dims)], leaf_stats[leaf, action, sum_reward_sq_col(n_dims)], n
    )
    if reward_var > params[SIGMA2_RTH]:
        return n_dims
    # condition 4 (ours, docs/paper-notes.md): the flag is 0/1, so its variance is p(1 - p)
    p = leaf_stats[leaf, action, sum_terminal_col(n_dims)] / n
    if p * (1.0 - p) > params[sigma2_tth_col(n_dims)]:
        return n_dims + 1
    return -1


@nb.njit(cache=True, error_model="numpy")
def _members(node_int: np.ndarray, sample_int: np.ndarray, n_actions: int, leaf: int, action: int, count: int) -> np.ndarray:
    """The slots of the samples of (leaf, action), (count,) int64."""
    out = np.empty(count, dtype=np.int64)
    slot = node_int[leaf, head_col(n_actions) + action]
    k = 0
    while slot >= 0 and k < count:
        out[k] = slot
        k += 1
        slot = sample_int[slot, S_NEXT]
    return out[:k]


@nb.njit(cache=True, error_model="numpy")
def _classify(sample_float: np.ndarray, members: np.ndarray, column: int) -> np.ndarray:
    """Fig. 4: group 1 (False) = value <= mean, group 2 (True) = the rest, on ``sample_float[:, column]``."""
    total = 0.0
    for slot in members:
        total += sample_float[slot, column]
    mean = total / members.shape[0]
    group2 = np.empty(members.shape[0], dtype=np.bool_)
    for k in range(members.shape[0]):
        group2[k] = sample_float[members[k], column] > mean
    return group2


@nb.njit(cache=True, error_model="numpy")
def _candidate_values(
    rule: int,
    sample_float: np.ndarray,
    members: np.ndarray,
    group2: np.ndarray,
    dim: int,
    low: float,
    high: float,
    out: np.ndarray,
) -> int:
    """The split values of dimension ``dim`` under ``rule`` into ``out``; returns how many."""
    if rule == AOM:
        # eq. 7: the average over the two groups of their mean coordinate
        sums = np.zeros(2)
        counts = np.zeros(2)
        for k in range(members.shape[0]):
            g = 1 if group2[k] else 0
            sums[g] += sample_float[members[k], S_STATE + dim]
            counts[g] += 1.0
        out[0] = (sums[0] / counts[0] + sums[1] / counts[1]) / 2.0
        return 1
    if rule == MOR:
        # eq. 19: the middle of the samples' range
        out[0] = (low + high) / 2.0
        return 1
    # eq. 20: N_split uniform values inside the samples' range
    for z in range(1, N_SPLIT + 1):
        out[z - 1] = low + (high - low) * z / (N_SPLIT + 1)
    return N_SPLIT


@nb.njit(cache=True, error_model="numpy")
def _purity(n1: float, n2: float) -> float:
    """eq. 8-9: Σ P(g) log P(g) over the two groups of one side (0 when pure, 0 log 0 = 0)."""
    total = n1 + n2
    out = 0.0
    for n in (n1, n2):
        if n > 0.0:
            p = n / total
            out += p * math.log(p)
    return out


@nb.njit(cache=True, error_model="numpy")
def _side_counts(
    sample_float: np.ndarray, members: np.ndarray, group2: np.ndarray, dim: int, value: float
) -> tuple[float, float, float, float]:
    """(group 1 left, group 2 left, group 1 right, group 2 right) for the split ``x[dim] <= value``."""
    l1 = l2 = r1 = r2 = 0.0
    for k in range(members.shape[0]):
        left = sample_float[members[k], S_STATE + dim] <= value
        if left and group2[k]:
            l2 += 1.0
        elif left:
            l1 += 1.0
        elif group2[k]:
            r2 += 1.0
        else:
            r1 += 1.0
    return l1, l2, r1, r2


@nb.njit(cache=True, error_model="numpy")
def _sample_range(sample_float: np.ndarray, members: np.ndarray, dim: int) -> tuple[float, float]:
    """(min, max) of the samples' coordinate ``dim``."""
    low, high = np.inf, -np.inf
    for slot in members:
        x = sample_float[slot, S_STATE + dim]
        low = min(low, x)
        high = max(high, x)
    return low, high


@nb.njit(cache=True, error_model="numpy")
def _score_candidates(
    node_float: np.ndarray,
    sample_float: np.ndarray,
    members: np.ndarray,
    group2: np.ndarray,
    rule: int,
    leaf: int,
    out: np.ndarray,
) -> int:
    """Fill ``out`` (d * N_SPLIT, 5) with rows [dim, value, range_d, score, valid], dims ascending; returns rows."""
    n_dims = node_float.shape[1] // 2
    values = np.empty(N_SPLIT)
    rows = 0
    for dim in range(n_dims):
        low, high = _sample_range(sample_float, members, dim)
        if not high > low:
            continue
        # eq. 11: range_d, normalized by the root's extent so dimensions compare
        range_d = (high - low) / (node_float[0, box_high_col(n_dims) + dim] - node_float[0, BOX_LOW + dim])
        box_low, box_high = node_float[leaf, BOX_LOW + dim], node_float[leaf, box_high_col(n_dims) + dim]
        for c in range(_candidate_values(rule, sample_float, members, group2, dim, low, high, values)):
            l1, l2, r1, r2 = _side_counts(sample_float, members, group2, dim, values[c])
            # valid: samples on both sides, value strictly inside the leaf's box
            valid = l1 + l2 > 0.0 and r1 + r2 > 0.0 and box_low < values[c] < box_high
            # eq. 10-11: range-weighted purity of the two sides
            out[rows, C_DIM] = dim
            out[rows, C_VALUE] = values[c]
            out[rows, C_RANGE] = range_d
            out[rows, C_SCORE] = (_purity(l1, l2) + _purity(r1, r2)) / range_d
            out[rows, C_VALID] = 1.0 if valid else 0.0
            rows += 1
    return rows


@nb.njit(cache=True, error_model="numpy")
def _best_candidate(table: np.ndarray, rows: int) -> int:
    """eq. 11's argmax over valid rows; ties -> larger range_d, then lower dim, then lower value (row order)."""
    best = -1
    for k in range(rows):
        if table[k, C_VALID] == 0.0:
            continue
        if (
            best < 0
            or table[k, C_SCORE] > table[best, C_SCORE]
            or (table[k, C_SCORE] == table[best, C_SCORE] and table[k, C_RANGE] > table[best, C_RANGE])
        ):
            best = k
    return best


@nb.njit(cache=True, error_model="numpy")
def tree_split_candidates(tree: Any, leaf: int, action: int, key: int, out: np.ndarray) -> int:
    """The candidate table of (leaf, action) classified by ``key`` (d_max, or d for reward) into ``out``.

    Returns the number of rows, or -1 when a group of the classification is empty.
    """
    node_int, node_float, leaf_stats = tree.node_int, tree.node_float, tree.leaf_stats
    sample_int, sample_float, meta = tree.sample_int, tree.sample_float, tree.meta
    n_actions = leaf_stats.shape[1]
    n_dims = node_float.shape[1] // 2
    members = _members(node_int, sample_int, n_actions, leaf, action, int(leaf_stats[leaf, action, COUNT]))
    if members.shape[0] == 0:
        return -1
    # Fig. 4: by Δi_{d_max} or by reward (or by the terminal flag, condition 4)
    if key < n_dims:
        column = s_delta_col(n_dims) + key
    elif key == n_dims:
        column = s_reward_col(n_dims)
    else:
        column = s_terminal_col(n_dims)
    group2 = _classify(sample_float, members, column)
    n_group2 = group2.sum()
    if n_group2 == 0 or n_group2 == group2.shape[0]:
        return -1
    return _score_candidates(node_float, sample_float, members, group2, meta[SPLIT_RULE], leaf, out)


@nb.njit(cache=True, error_model="numpy")
def _init_child(node_int: np.ndarray, node_float: np.ndarray, leaf_stats: np.ndarray, parent: int, child: int) -> None:
    """A fresh leaf under ``parent`` with its box and its planning counts (children inherit them)."""
    n_actions = leaf_stats.shape[1]
    # element by element, as kernels.advance says why
    for j in range(node_int.shape[1]):
        node_int[child, j] = node_int[parent, j]
    for j in range(node_float.shape[1]):
        node_float[child, j] = node_float[parent, j]
    node_int[child, LEFT] = -1
    node_int[child, RIGHT] = -1
    node_int[child, SPLIT_DIM] = -1
    node_int[child, PARENT] = parent
    node_int[child, DEPTH] = node_int[parent, DEPTH] + 1
    # heads and eviction counters start empty; plan_count and plan_count_a stay copied from the parent
    node_int[child, head_col(n_actions) :] = 0
    node_int[child, head_col(n_actions) : evictions_col(n_actions)] = -1
    node_float[child, SPLIT_VALUE] = 0.0
    leaf_stats[child] = 0.0


@nb.njit(cache=True, error_model="numpy")
def _split(
    node_int: np.ndarray,
    node_float: np.ndarray,
    leaf_stats: np.ndarray,
    sample_int: np.ndarray,
    sample_float: np.ndarray,
    meta: np.ndarray,
    leaf: int,
    dim: int,
    value: float,
) -> None:
    """Split ``leaf`` at ``x[dim] <= value``; its stored samples (all actions) move to the two children."""
    n_actions = leaf_stats.shape[1]
    n_dims = node_float.shape[1] // 2
    left, right = meta[N_NODES], meta[N_NODES] + 1
    _init_child(node_int, node_float, leaf_stats, leaf, left)
    _init_child(node_int, node_float, leaf_stats, leaf, right)
    node_float[left, box_high_col(n_dims) + dim] = value
    node_float[right, BOX_LOW + dim] = value
    for action in range(n_actions):
        slot = node_int[leaf, head_col(n_actions) + action]
        while slot >= 0:
            nxt = sample_int[slot, S_NEXT]
            child = left if sample_float[slot, S_STATE + dim] <= value else right
            _link(node_int, sample_int, n_actions, child, action, slot)
            _accumulate(leaf_stats, child, action, sample_float, slot, 1.0)
            slot = nxt
    # the leaf becomes an internal node: no samples, no sums
    node_int[leaf, LEFT] = left
    node_int[leaf, RIGHT] = right
    node_int[leaf, SPLIT_DIM] = dim
    node_int[leaf, head_col(n_actions) :] = 0
    node_int[leaf, head_col(n_actions) : evictions_col(n_actions)] = -1
    node_float[leaf, SPLIT_VALUE] = value
    leaf_stats[leaf] = 0.0
    meta[N_NODES] += 2
    meta[N_LEAVES] += 1
    meta[MAX_DEPTH] = max(meta[MAX_DEPTH], node_int[left, DEPTH])


@nb.njit(cache=True, error_model="numpy")
def tree_try_split(tree: Any, leaf: int, action: int) -> bool:
    """Algorithm 3 steps 5-19 on (leaf, action): split when the conditions hold and a valid candidate exists."""
    key = tree_split_key(tree.leaf_stats, tree.params, leaf, action)
    # conditions 1 and (2 or 3); and room for two more nodes
    if key < 0 or tree.meta[N_NODES] + 2 > tree.node_int.shape[0]:
        return False
    n_dims = tree.node_float.shape[1] // 2
    table = np.empty((n_dims * N_SPLIT, N_CANDIDATE_COLUMNS))
    rows = tree_split_candidates(tree, leaf, action, key, table)
    best = _best_candidate(table, rows)
    if best < 0:
        return False
    _split(
        tree.node_int,
        tree.node_float,
        tree.leaf_stats,
        tree.sample_int,
        tree.sample_float,
        tree.meta,
        leaf,
        int(table[best, C_DIM]),
        table[best, C_VALUE],
    )
    return True


@nb.njit(cache=True, error_model="numpy")
def tree_insert(tree: Any, state: np.ndarray, action: int, next_state: np.ndarray, reward: float, terminal: bool) -> bool:
    """Update-TreeModel(i_t, a, i_{t+1}, r) of Algorithm 2 step 7: store the sample, then try to split its leaf.

    Returns whether a split happened.
    """
    leaf = tree_add_sample(tree, state, action, next_state, reward, terminal)
    # the split search runs only when conditions 1 and (2 or 3) hold
    if tree_split_key(tree.leaf_stats, tree.params, leaf, action) < 0:
        return False
    return tree_try_split(tree, leaf, action)
