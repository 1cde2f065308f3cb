"""The tree model of section 3.2: a regression tree over the continuous state space that predicts, per leaf and
action, the mean state variation Δi (eq. 4-5, 14, 17) and the mean reward (eq. 5, 15).

All state lives in seven preallocated numpy arrays, so the model is saved bit-exactly as plain arrays, shared
between processes, and updated from compiled code: every operation is an ``@numba.njit`` function over the
arrays (``tree_insert``, ``tree_lookup``, ``tree_predict``, ``tree_count_planning``, ...), and
:class:`TreeModel` only builds, validates and inspects them.

Array layout (d = state dimensions, A = actions, M = ``memory``, P = ``2 * max_leaves - 1`` node slots):

- ``node_int`` (P, 6 + 3A) int64, one row per node:
  ``[left, right, parent, split_dim, depth, plan_count, plan_count_a (A), head_a (A), evictions_a (A)]``.
  A leaf has ``left = right = split_dim = -1``; an internal node sends a point left when
  ``x[split_dim] <= split_value``. ``plan_count`` = C_Node(i) and ``plan_count_a`` = C_Node(i,a) of eq. 13;
  ``head_a`` is the first stored sample of (leaf, a) in a doubly linked list through ``sample_int``;
  ``evictions_a`` counts subtractions since the sums of (leaf, a) were last recomputed exactly.
- ``node_float`` (P, 1 + 2d) float64: ``[split_value, box_low (d), box_high (d)]``; a leaf's box is
  ``(box_low, box_high]`` per dimension (closed below only on the root's lower bound).
- ``leaf_stats`` (P, A, 4 + 2d) float64, sums over the samples of action a stored in the leaf:
  ``[N_a, ΣΔi_d (d), ΣΔi_d² (d), Σr, Σr², Σterminal]`` with Δi normalized by ``delta_scale``; zero for
  internal nodes.
- ``sample_int`` (M, 4) int64, the FIFO ring of stored samples: ``[leaf, action, prev, next]`` (-1 = none).
- ``sample_float`` (M, 2 + 2d) float64: ``[i_t (d, clipped into the root box), Δi / delta_scale (d), r, terminal]``.
- ``meta`` (7,) int64: ``[n_nodes, n_leaves, depth, ring_pos, ring_size, n_inserts, split_rule]``.
- ``params`` (3 + d,) float64: ``[N_th, σ²_sth, σ²_rth, delta_scale (d)]``.

The njit kernels take the arrays in this order (``*tree`` below stands for all seven):
``tree_insert(*tree, state, action, next_state, reward, terminal) -> bool``.
See docs/tree-model.md for the split procedure and docs/paper-notes.md for the choices the paper leaves open.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numba as nb
import numpy as np

# node_int columns; the per-action blocks start at PLAN_COUNT_A, PLAN_COUNT_A + A, PLAN_COUNT_A + 2A
LEFT, RIGHT, PARENT, SPLIT_DIM, DEPTH, PLAN_COUNT, PLAN_COUNT_A = 0, 1, 2, 3, 4, 5, 6
# node_float columns: SPLIT_VALUE, then box_low at BOX_LOW, box_high at BOX_LOW + d
SPLIT_VALUE, BOX_LOW = 0, 1
# leaf_stats columns: COUNT, then ΣΔi at SUM_DELTA, ΣΔi² at SUM_DELTA + d, Σr, Σr², Σterminal at 1 + 2d, 2 + 2d, 3 + 2d
COUNT, SUM_DELTA = 0, 1
# sample_int columns
S_LEAF, S_ACTION, S_PREV, S_NEXT = 0, 1, 2, 3
# meta entries
N_NODES, N_LEAVES, MAX_DEPTH, RING_POS, RING_SIZE, N_INSERTS, SPLIT_RULE = 0, 1, 2, 3, 4, 5, 6
META_SIZE = 7
# params entries: thresholds, then delta_scale at DELTA_SCALE
N_TH, SIGMA2_STH, SIGMA2_RTH, DELTA_SCALE = 0, 1, 2, 3

SPLIT_RULES = {"aom": 0, "mor": 1, "uss": 2}
AOM, MOR, USS = 0, 1, 2
# eq. 20: N_split, the number of uniform split values per dimension
N_SPLIT = 3
# candidate table columns (tree_split_candidates)
C_DIM, C_VALUE, C_RANGE, C_SCORE, C_VALID = 0, 1, 2, 3, 4


# ---------------------------------------------------------------------------------------------------------------
# Lookup and prediction (eq. 14-17)
#
# The per-step functions use error_model="numpy" (a float division by zero gives inf/nan instead of raising) and
# call no other array-taking njit function: otherwise numba keeps an atomic reference count increment and
# decrement of every array argument on each call (~10 ns per array), more than the O(depth + d) work itself.
# ---------------------------------------------------------------------------------------------------------------


@nb.njit(cache=True, error_model="numpy")
def tree_lookup(node_int: np.ndarray, node_float: np.ndarray, state: np.ndarray) -> int:
    """The leaf whose box holds ``state``: go left when ``state[split_dim] <= split_value``. O(depth)."""
    node = 0
    while node_int[node, LEFT] >= 0:
        if state[node_int[node, SPLIT_DIM]] <= node_float[node, SPLIT_VALUE]:
            node = node_int[node, LEFT]
        else:
            node = node_int[node, RIGHT]
    return node


@nb.njit(cache=True, error_model="numpy")
def tree_predict_leaf(
    leaf_stats: np.ndarray, params: np.ndarray, leaf: int, action: int, mu_out: np.ndarray
) -> tuple[bool, float, bool]:
    """(known, r̄, terminal) of (leaf, action); ``mu_out`` (d,) receives μ_a^i in the state's units (eq. 14-15).

    ``known`` is False when the leaf stores no sample of ``action`` (``mu_out`` is then zero); terminal is
    predicted when more than half of the leaf's samples of ``action`` were terminal.
    """
    n_dims = mu_out.shape[0]
    n = leaf_stats[leaf, action, COUNT]
    if n <= 0.0:
        for d in range(n_dims):
            mu_out[d] = 0.0
        return False, 0.0, False
    # eq. 5, back in the units of the state: μ * delta_scale
    for d in range(n_dims):
        mu_out[d] = leaf_stats[leaf, action, SUM_DELTA + d] / n * params[DELTA_SCALE + d]
    reward = leaf_stats[leaf, action, 1 + 2 * n_dims] / n
    terminal = leaf_stats[leaf, action, 3 + 2 * n_dims] / n > 0.5
    return True, reward, terminal


@nb.njit(cache=True, error_model="numpy")
def tree_predict(
    node_int: np.ndarray,
    node_float: np.ndarray,
    leaf_stats: np.ndarray,
    params: np.ndarray,
    state: np.ndarray,
    action: int,
    mu_out: np.ndarray,
) -> tuple[bool, float, bool]:
    """:func:`tree_lookup` then :func:`tree_predict_leaf`: the next state is ``state + mu_out`` (eq. 17)."""
    # (both written out again rather than called: see the note on reference counting above)
    leaf = 0
    while node_int[leaf, LEFT] >= 0:
        if state[node_int[leaf, SPLIT_DIM]] <= node_float[leaf, SPLIT_VALUE]:
            leaf = node_int[leaf, LEFT]
        else:
            leaf = node_int[leaf, RIGHT]
    n_dims = mu_out.shape[0]
    n = leaf_stats[leaf, action, COUNT]
    if n <= 0.0:
        for d in range(n_dims):
            mu_out[d] = 0.0
        return False, 0.0, False
    for d in range(n_dims):
        mu_out[d] = leaf_stats[leaf, action, SUM_DELTA + d] / n * params[DELTA_SCALE + d]
    return True, leaf_stats[leaf, action, 1 + 2 * n_dims] / n, leaf_stats[leaf, action, 3 + 2 * n_dims] / n > 0.5


@nb.njit(cache=True, error_model="numpy")
def tree_count_planning(node_int: np.ndarray, leaf: int, action: int) -> None:
    """One more planning update from ``leaf`` with ``action``: C_Node(i) and C_Node(i,a) of eq. 13."""
    node_int[leaf, PLAN_COUNT] += 1
    node_int[leaf, PLAN_COUNT_A + action] += 1


# ---------------------------------------------------------------------------------------------------------------
# Storing a sample (Algorithm 3 steps 1-4) into the FIFO ring and the per-(leaf, action) lists and sums
# ---------------------------------------------------------------------------------------------------------------


@nb.njit(cache=True, error_model="numpy")
def tree_add_sample(
    node_int: np.ndarray,
    node_float: np.ndarray,
    leaf_stats: np.ndarray,
    sample_int: np.ndarray,
    sample_float: np.ndarray,
    meta: np.ndarray,
    params: np.ndarray,
    state: np.ndarray,
    action: int,
    next_state: np.ndarray,
    reward: float,
    terminal: bool,
) -> int:
    """Store one sample in its leaf, dropping the ring's oldest when ``memory`` are stored; returns the leaf.

    The per-step half of :func:`tree_insert` (no split check), O(depth + d). ``state``/``next_state`` must be finite.
    """
    n_actions = leaf_stats.shape[1]
    n_dims = state.shape[0]
    memory = sample_int.shape[0]
    head_col = PLAN_COUNT_A + n_actions
    slot = meta[RING_POS]
    if meta[RING_SIZE] < memory:
        meta[RING_SIZE] += 1
    else:
        # the ring is full: unlink its oldest sample from the list of its (leaf, action) ...
        old_leaf, old_action = sample_int[slot, S_LEAF], sample_int[slot, S_ACTION]
        prev, nxt = sample_int[slot, S_PREV], sample_int[slot, S_NEXT]
        if prev >= 0:
            sample_int[prev, S_NEXT] = nxt
        else:
            node_int[old_leaf, head_col + old_action] = nxt
        if nxt >= 0:
            sample_int[nxt, S_PREV] = prev
        # ... and subtract its terms of eq. 5-6 from the leaf's sums
        leaf_stats[old_leaf, old_action, COUNT] -= 1.0
        for d in range(n_dims):
            delta = sample_float[slot, n_dims + d]
            leaf_stats[old_leaf, old_action, SUM_DELTA + d] -= delta
            leaf_stats[old_leaf, old_action, SUM_DELTA + n_dims + d] -= delta * delta
        old_reward = sample_float[slot, 2 * n_dims]
        leaf_stats[old_leaf, old_action, 1 + 2 * n_dims] -= old_reward
        leaf_stats[old_leaf, old_action, 2 + 2 * n_dims] -= old_reward * old_reward
        leaf_stats[old_leaf, old_action, 3 + 2 * n_dims] -= sample_float[slot, 2 * n_dims + 1]
        # subtractions accumulate rounding error: recompute after as many evictions as samples remain (amortized O(1))
        evictions_col = head_col + n_actions + old_action
        node_int[old_leaf, evictions_col] += 1
        if node_int[old_leaf, evictions_col] >= leaf_stats[old_leaf, old_action, COUNT]:
            # (written out rather than called: see the note on reference counting above)
            node_int[old_leaf, evictions_col] = 0
            for c in range(leaf_stats.shape[2]):
                leaf_stats[old_leaf, old_action, c] = 0.0
            member = node_int[old_leaf, head_col + old_action]
            while member >= 0:
                leaf_stats[old_leaf, old_action, COUNT] += 1.0
                for d in range(n_dims):
                    delta = sample_float[member, n_dims + d]
                    leaf_stats[old_leaf, old_action, SUM_DELTA + d] += delta
                    leaf_stats[old_leaf, old_action, SUM_DELTA + n_dims + d] += delta * delta
                member_reward = sample_float[member, 2 * n_dims]
                leaf_stats[old_leaf, old_action, 1 + 2 * n_dims] += member_reward
                leaf_stats[old_leaf, old_action, 2 + 2 * n_dims] += member_reward * member_reward
                leaf_stats[old_leaf, old_action, 3 + 2 * n_dims] += sample_float[member, 2 * n_dims + 1]
                member = sample_int[member, S_NEXT]
    # i_t clipped into the root box (NaN goes to low), eq. 4's Δi in units of delta_scale, r, terminal
    for d in range(n_dims):
        sample_float[slot, d] = min(node_float[0, BOX_LOW + n_dims + d], max(node_float[0, BOX_LOW + d], state[d]))
        sample_float[slot, n_dims + d] = (next_state[d] - state[d]) / params[DELTA_SCALE + d]
    sample_float[slot, 2 * n_dims] = reward
    sample_float[slot, 2 * n_dims + 1] = 1.0 if terminal else 0.0
    # drop it to its leaf (the stored, clipped state)
    leaf = 0
    while node_int[leaf, LEFT] >= 0:
        if sample_float[slot, node_int[leaf, SPLIT_DIM]] <= node_float[leaf, SPLIT_VALUE]:
            leaf = node_int[leaf, LEFT]
        else:
            leaf = node_int[leaf, RIGHT]
    # push it at the head of the list of (leaf, action)
    head = node_int[leaf, head_col + action]
    sample_int[slot, S_LEAF] = leaf
    sample_int[slot, S_ACTION] = action
    sample_int[slot, S_PREV] = -1
    sample_int[slot, S_NEXT] = head
    if head >= 0:
        sample_int[head, S_PREV] = slot
    node_int[leaf, head_col + action] = slot
    # Algorithm 3 step 3: N_a and the sums of eq. 5-6
    leaf_stats[leaf, action, COUNT] += 1.0
    for d in range(n_dims):
        delta = sample_float[slot, n_dims + d]
        leaf_stats[leaf, action, SUM_DELTA + d] += delta
        leaf_stats[leaf, action, SUM_DELTA + n_dims + d] += delta * delta
    leaf_stats[leaf, action, 1 + 2 * n_dims] += reward
    leaf_stats[leaf, action, 2 + 2 * n_dims] += reward * reward
    leaf_stats[leaf, action, 3 + 2 * n_dims] += sample_float[slot, 2 * n_dims + 1]
    meta[RING_POS] = slot + 1 if slot + 1 < memory else 0
    meta[N_INSERTS] += 1
    # every array used last here, in one block: numba then drops the reference counting of the arguments
    _ = (
        node_int.size
        + node_float.size
        + leaf_stats.size
        + sample_int.size
        + sample_float.size
        + params.size
        + state.size
        + next_state.size
    )
    return leaf


@nb.njit(cache=True, error_model="numpy")
def _link(node_int: np.ndarray, sample_int: np.ndarray, n_actions: int, leaf: int, action: int, slot: int) -> None:
    """Push ``slot`` at the head of the list of (leaf, action)."""
    head_col = PLAN_COUNT_A + n_actions + action
    head = node_int[leaf, head_col]
    sample_int[slot, S_LEAF] = leaf
    sample_int[slot, S_ACTION] = action
    sample_int[slot, S_PREV] = -1
    sample_int[slot, S_NEXT] = head
    if head >= 0:
        sample_int[head, S_PREV] = slot
    node_int[leaf, head_col] = slot


@nb.njit(cache=True, error_model="numpy")
def _accumulate(leaf_stats: np.ndarray, leaf: int, action: int, sample_float: np.ndarray, slot: int) -> None:
    """Add the terms of eq. 5-6 of sample ``slot`` to the sums of (leaf, action)."""
    n_dims = (leaf_stats.shape[2] - 4) // 2
    leaf_stats[leaf, action, COUNT] += 1.0
    for d in range(n_dims):
        delta = sample_float[slot, n_dims + d]
        leaf_stats[leaf, action, SUM_DELTA + d] += delta
        leaf_stats[leaf, action, SUM_DELTA + n_dims + d] += delta * delta
    reward = sample_float[slot, 2 * n_dims]
    leaf_stats[leaf, action, 1 + 2 * n_dims] += reward
    leaf_stats[leaf, action, 2 + 2 * n_dims] += reward * reward
    leaf_stats[leaf, action, 3 + 2 * n_dims] += sample_float[slot, 2 * n_dims + 1]


# ---------------------------------------------------------------------------------------------------------------
# Split conditions (section 3.2) and classification (Fig. 4)
# ---------------------------------------------------------------------------------------------------------------


@nb.njit(cache=True, error_model="numpy")
def _variance(total: float, total_sq: float, n: float) -> float:
    """eq. 6 with the square: E[x²] - E[x]², tiny negatives from rounding clipped to 0."""
    mean = total / n
    return max(total_sq / n - mean * mean, 0.0)


@nb.njit(cache=True, error_model="numpy")
def tree_split_key(leaf_stats: np.ndarray, params: np.ndarray, leaf: int, action: int) -> int:
    """Whether (leaf, action) asks for a split, condition 1 and (2 or 3): the classification key of Fig. 4, or -1.

    The key is d_max when condition 2 holds (classify by Δi_{d_max}), d when only condition 3 holds (by reward).
    """
    n_dims = (leaf_stats.shape[2] - 4) // 2
    n = leaf_stats[leaf, action, COUNT]
    # condition 1: N_a > N_th (strict)
    if not (n > params[N_TH] and n > 0.0):
        return -1
    # condition 2: the dimension of maximum σ²_d, if it exceeds σ²_sth (ties -> lower d)
    best_dim, best_var = -1, params[SIGMA2_STH]
    for d in range(n_dims):
        var = _variance(leaf_stats[leaf, action, SUM_DELTA + d], leaf_stats[leaf, action, SUM_DELTA + n_dims + d], n)
        if var > best_var:
            best_dim, best_var = d, var
    if best_dim >= 0:
        return best_dim
    # condition 3: σ²_r > σ²_rth
    if _variance(leaf_stats[leaf, action, 1 + 2 * n_dims], leaf_stats[leaf, action, 2 + 2 * n_dims], n) > params[SIGMA2_RTH]:
        return n_dims
    return -1


@nb.njit(cache=True, error_model="numpy")
def _members(node_int: np.ndarray, sample_int: np.ndarray, n_actions: int, leaf: int, action: int, count: int) -> np.ndarray:
    """The slots of the samples of (leaf, action), (count,) int64."""
    out = np.empty(count, dtype=np.int64)
    slot = node_int[leaf, PLAN_COUNT_A + n_actions + action]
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


# ---------------------------------------------------------------------------------------------------------------
# Candidate split values (eq. 7, 19, 20) and their scores (eq. 8-11)
# ---------------------------------------------------------------------------------------------------------------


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
            sums[g] += sample_float[members[k], dim]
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
        left = sample_float[members[k], dim] <= value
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
        x = sample_float[slot, dim]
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
        range_d = (high - low) / (node_float[0, BOX_LOW + n_dims + dim] - node_float[0, BOX_LOW + dim])
        box_low, box_high = node_float[leaf, BOX_LOW + dim], node_float[leaf, BOX_LOW + n_dims + dim]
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
def tree_split_candidates(
    node_int: np.ndarray,
    node_float: np.ndarray,
    leaf_stats: np.ndarray,
    sample_int: np.ndarray,
    sample_float: np.ndarray,
    meta: np.ndarray,
    params: np.ndarray,
    leaf: int,
    action: int,
    key: int,
    out: np.ndarray,
) -> int:
    """The candidate table of (leaf, action) classified by ``key`` (d_max, or d for reward) into ``out``.

    Returns the number of rows, or -1 when a group of the classification is empty.
    """
    n_actions = leaf_stats.shape[1]
    n_dims = node_float.shape[1] // 2
    members = _members(node_int, sample_int, n_actions, leaf, action, int(leaf_stats[leaf, action, COUNT]))
    if members.shape[0] == 0:
        return -1
    # Fig. 4: by Δi_{d_max} (column d + d_max) or by reward (column 2d)
    column = n_dims + key if key < n_dims else 2 * n_dims
    group2 = _classify(sample_float, members, column)
    n_group2 = group2.sum()
    if n_group2 == 0 or n_group2 == group2.shape[0]:
        return -1
    return _score_candidates(node_float, sample_float, members, group2, meta[SPLIT_RULE], leaf, out)


# ---------------------------------------------------------------------------------------------------------------
# The split and the insert (Algorithm 3)
# ---------------------------------------------------------------------------------------------------------------


@nb.njit(cache=True, error_model="numpy")
def _init_child(node_int: np.ndarray, node_float: np.ndarray, leaf_stats: np.ndarray, parent: int, child: int) -> None:
    """A fresh leaf under ``parent`` with its box and its planning counts (children inherit them)."""
    n_actions = leaf_stats.shape[1]
    node_int[child, :] = node_int[parent, :]
    node_int[child, LEFT] = -1
    node_int[child, RIGHT] = -1
    node_int[child, SPLIT_DIM] = -1
    node_int[child, PARENT] = parent
    node_int[child, DEPTH] = node_int[parent, DEPTH] + 1
    # heads and eviction counters start empty; plan_count and plan_count_a stay copied from the parent
    node_int[child, PLAN_COUNT_A + n_actions :] = 0
    node_int[child, PLAN_COUNT_A + n_actions : PLAN_COUNT_A + 2 * n_actions] = -1
    node_float[child, :] = node_float[parent, :]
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
    node_float[left, BOX_LOW + n_dims + dim] = value
    node_float[right, BOX_LOW + dim] = value
    for action in range(n_actions):
        slot = node_int[leaf, PLAN_COUNT_A + n_actions + action]
        while slot >= 0:
            nxt = sample_int[slot, S_NEXT]
            child = left if sample_float[slot, dim] <= value else right
            _link(node_int, sample_int, n_actions, child, action, slot)
            _accumulate(leaf_stats, child, action, sample_float, slot)
            slot = nxt
    # the leaf becomes an internal node: no samples, no sums
    node_int[leaf, LEFT] = left
    node_int[leaf, RIGHT] = right
    node_int[leaf, SPLIT_DIM] = dim
    node_int[leaf, PLAN_COUNT_A + n_actions :] = 0
    node_int[leaf, PLAN_COUNT_A + n_actions : PLAN_COUNT_A + 2 * n_actions] = -1
    node_float[leaf, SPLIT_VALUE] = value
    leaf_stats[leaf] = 0.0
    meta[N_NODES] += 2
    meta[N_LEAVES] += 1
    meta[MAX_DEPTH] = max(meta[MAX_DEPTH], node_int[left, DEPTH])


@nb.njit(cache=True, error_model="numpy")
def tree_try_split(
    node_int: np.ndarray,
    node_float: np.ndarray,
    leaf_stats: np.ndarray,
    sample_int: np.ndarray,
    sample_float: np.ndarray,
    meta: np.ndarray,
    params: np.ndarray,
    leaf: int,
    action: int,
) -> bool:
    """Algorithm 3 steps 5-19 on (leaf, action): split when the conditions hold and a valid candidate exists."""
    key = tree_split_key(leaf_stats, params, leaf, action)
    # conditions 1 and (2 or 3); and room for two more nodes
    if key < 0 or meta[N_NODES] + 2 > node_int.shape[0]:
        return False
    n_dims = node_float.shape[1] // 2
    table = np.empty((n_dims * N_SPLIT, 5))
    rows = tree_split_candidates(
        node_int, node_float, leaf_stats, sample_int, sample_float, meta, params, leaf, action, key, table
    )
    best = _best_candidate(table, rows)
    if best < 0:
        return False
    _split(
        node_int, node_float, leaf_stats, sample_int, sample_float, meta, leaf, int(table[best, C_DIM]), table[best, C_VALUE]
    )
    return True


@nb.njit(cache=True, error_model="numpy")
def tree_insert(
    node_int: np.ndarray,
    node_float: np.ndarray,
    leaf_stats: np.ndarray,
    sample_int: np.ndarray,
    sample_float: np.ndarray,
    meta: np.ndarray,
    params: np.ndarray,
    state: np.ndarray,
    action: int,
    next_state: np.ndarray,
    reward: float,
    terminal: bool,
) -> bool:
    """Update-TreeModel(i_t, a, i_{t+1}, r) of Algorithm 2 step 7: store the sample, then try to split its leaf.

    Returns whether a split happened. Equivalent to :func:`tree_add_sample` followed by
    ``tree_split_key(...) >= 0 and tree_try_split(...)``; a kernel that writes those two lines in its own loop
    saves numba's reference counting of the seven arrays on every call (see docs/tree-model.md).
    """
    leaf = tree_add_sample(
        node_int, node_float, leaf_stats, sample_int, sample_float, meta, params, state, action, next_state, reward, terminal
    )
    # the split search runs only when conditions 1 and (2 or 3) hold
    if tree_split_key(leaf_stats, params, leaf, action) < 0:
        return False
    return tree_try_split(node_int, node_float, leaf_stats, sample_int, sample_float, meta, params, leaf, action)


# ---------------------------------------------------------------------------------------------------------------
# Structural check of a set of arrays (from_arrays refuses damaged ones)
# ---------------------------------------------------------------------------------------------------------------

_CHECK_MESSAGES = {
    1: "meta is inconsistent (n_nodes, n_leaves, ring position or size out of range)",
    2: "node {i}: child indices out of range or not a pair (left, left + 1) after the node",
    3: "node {i}: parent pointer or depth does not match the tree",
    4: "node {i}: split_dim out of range, or split_value not strictly inside its box",
    5: "node {i}: box does not match its parent's box cut at the split",
    6: "node {i}: planning counts negative or plan_count != sum of plan_count_a",
    7: "node {i}: internal or unused node holds samples, sums or list heads",
    8: "sample slot {i}: leaf or action out of range, or its state is not in its leaf",
    9: "list of node {i}: broken links (wrong leaf/action, prev pointer, or a cycle)",
    10: "node {i}: statistics do not match the stored samples",
    11: "meta: the recorded depth differs from the deepest leaf",
    12: "unused sample slot {i} is not blank",
    13: "sample slot {i}: terminal flag is not 0 or 1",
}


@nb.njit(cache=True, error_model="numpy")
def _check_nodes(node_int: np.ndarray, node_float: np.ndarray, meta: np.ndarray) -> tuple[int, int]:
    """(error code, node) for the first broken node of the tree structure, (0, -1) when it is sound."""
    n_nodes = meta[N_NODES]
    n_dims = node_float.shape[1] // 2
    n_actions = (node_int.shape[1] - PLAN_COUNT_A) // 3
    if node_int[0, PARENT] != -1 or node_int[0, DEPTH] != 0:
        return 3, 0
    depth, n_leaves = 0, 0
    for i in range(n_nodes):
        plan = node_int[i, PLAN_COUNT_A : PLAN_COUNT_A + n_actions]
        if node_int[i, PLAN_COUNT] < 0 or plan.min() < 0 or plan.sum() != node_int[i, PLAN_COUNT]:
            return 6, i
        left, right = node_int[i, LEFT], node_int[i, RIGHT]
        if left == -1 and right == -1 and node_int[i, SPLIT_DIM] == -1:
            if node_float[i, SPLIT_VALUE] != 0.0:
                return 4, i
            depth = max(depth, node_int[i, DEPTH])
            n_leaves += 1
            continue
        if not (i < left < n_nodes and right == left + 1):
            return 2, i
        dim, value = node_int[i, SPLIT_DIM], node_float[i, SPLIT_VALUE]
        if not (0 <= dim < n_dims and node_float[i, BOX_LOW + dim] < value < node_float[i, BOX_LOW + n_dims + dim]):
            return 4, i
        for child in (left, right):
            if node_int[child, PARENT] != i or node_int[child, DEPTH] != node_int[i, DEPTH] + 1:
                return 3, child
            box = node_float[i, BOX_LOW:].copy()
            box[n_dims + dim if child == left else dim] = value
            if not np.array_equal(node_float[child, BOX_LOW:], box):
                return 5, child
    if depth != meta[MAX_DEPTH]:
        return 11, -1
    # with each child claimed by one parent, the leaf count proves every node is in the tree
    if n_leaves != meta[N_LEAVES]:
        return 1, -1
    return 0, -1


@nb.njit(cache=True, error_model="numpy")
def _check_lists(
    node_int: np.ndarray,
    node_float: np.ndarray,
    leaf_stats: np.ndarray,
    sample_int: np.ndarray,
    sample_float: np.ndarray,
    meta: np.ndarray,
) -> tuple[int, int]:
    """(error code, index) for the first broken sample list or statistic, (0, -1) when all are sound."""
    n_actions, n_dims = leaf_stats.shape[1], node_float.shape[1] // 2
    fresh = np.zeros((1, 1, leaf_stats.shape[2]))
    total = 0
    for i in range(node_int.shape[0]):
        is_leaf = i < meta[N_NODES] and node_int[i, LEFT] == -1
        for action in range(n_actions):
            slot, prev, length = node_int[i, PLAN_COUNT_A + n_actions + action], -1, 0
            if (not is_leaf and slot != -1) or node_int[i, PLAN_COUNT_A + 2 * n_actions + action] < 0:
                return 7, i
            fresh[:] = 0.0
            magnitude = 0.0
            while slot >= 0:
                if (
                    slot >= meta[RING_SIZE]
                    or sample_int[slot, S_LEAF] != i
                    or sample_int[slot, S_ACTION] != action
                    or sample_int[slot, S_PREV] != prev
                    or length > meta[RING_SIZE]
                ):
                    return 9, i
                _accumulate(fresh, 0, 0, sample_float, slot)
                magnitude += 1.0 + np.abs(sample_float[slot, n_dims:]).sum() ** 2
                prev, slot, length = slot, sample_int[slot, S_NEXT], length + 1
            if slot != -1:
                return 9, i
            total += length
            if np.abs(leaf_stats[i, action] - fresh[0, 0]).max() > 1e-7 * magnitude or leaf_stats[i, action, COUNT] != length:
                return 10, i
    if total != meta[RING_SIZE]:
        return 9, -1
    return 0, -1


@nb.njit(cache=True, error_model="numpy")
def _check_samples(
    node_int: np.ndarray, node_float: np.ndarray, sample_int: np.ndarray, sample_float: np.ndarray, meta: np.ndarray
) -> tuple[int, int]:
    """(error code, slot) for the first stored sample outside its leaf or unused slot not blank, else (0, -1)."""
    n_dims = node_float.shape[1] // 2
    n_actions = (node_int.shape[1] - PLAN_COUNT_A) // 3
    for slot in range(sample_int.shape[0]):
        if slot >= meta[RING_SIZE]:
            if sample_int[slot].max() != -1 or sample_int[slot].min() != -1 or np.any(sample_float[slot] != 0.0):
                return 12, slot
            continue
        leaf, action = sample_int[slot, S_LEAF], sample_int[slot, S_ACTION]
        state = sample_float[slot, :n_dims]
        if not (0 <= leaf < meta[N_NODES] and 0 <= action < n_actions):
            return 8, slot
        inside = np.all(state >= node_float[0, BOX_LOW : BOX_LOW + n_dims]) and np.all(
            state <= node_float[0, BOX_LOW + n_dims :]
        )
        if not inside or tree_lookup(node_int, node_float, state) != leaf:
            return 8, slot
        if sample_float[slot, 2 * n_dims + 1] != 0.0 and sample_float[slot, 2 * n_dims + 1] != 1.0:
            return 13, slot
    return 0, -1


@nb.njit(cache=True, error_model="numpy")
def _check_unused(node_int: np.ndarray, node_float: np.ndarray, leaf_stats: np.ndarray, meta: np.ndarray) -> int:
    """The first unused node slot that is not blank, or -1."""
    n_actions = leaf_stats.shape[1]
    for i in range(meta[N_NODES], node_int.shape[0]):
        blank_ints = (
            np.all(node_int[i, : SPLIT_DIM + 1] == -1)
            and np.all(node_int[i, DEPTH : PLAN_COUNT_A + n_actions] == 0)
            and np.all(node_int[i, PLAN_COUNT_A + n_actions : PLAN_COUNT_A + 2 * n_actions] == -1)
            and np.all(node_int[i, PLAN_COUNT_A + 2 * n_actions :] == 0)
        )
        if not blank_ints or np.any(node_float[i] != 0.0) or np.any(leaf_stats[i] != 0.0):
            return i
    return -1


@nb.njit(cache=True, error_model="numpy")
def tree_check(
    node_int: np.ndarray,
    node_float: np.ndarray,
    leaf_stats: np.ndarray,
    sample_int: np.ndarray,
    sample_float: np.ndarray,
    meta: np.ndarray,
) -> tuple[int, int]:
    """(error code, index) of the first broken structural invariant, (0, -1) when the arrays are a sound tree."""
    max_nodes, memory = node_int.shape[0], sample_int.shape[0]
    n_nodes, ring_pos, ring_size = meta[N_NODES], meta[RING_POS], meta[RING_SIZE]
    if not (
        0 < n_nodes <= max_nodes
        and n_nodes % 2 == 1
        and meta[N_LEAVES] == (n_nodes + 1) // 2
        and 0 <= ring_size <= memory
        and 0 <= ring_pos < memory
        and meta[N_INSERTS] >= ring_size
        and (ring_size == memory or ring_pos == ring_size)
        and meta[MAX_DEPTH] >= 0
    ):
        return 1, -1
    code, index = _check_nodes(node_int, node_float, meta)
    if code == 0:
        unused = _check_unused(node_int, node_float, leaf_stats, meta)
        if unused >= 0:
            return 7, unused
        code, index = _check_samples(node_int, node_float, sample_int, sample_float, meta)
    if code == 0:
        code, index = _check_lists(node_int, node_float, leaf_stats, sample_int, sample_float, meta)
    return code, index


# ---------------------------------------------------------------------------------------------------------------
# The Python wrapper
# ---------------------------------------------------------------------------------------------------------------

ARRAY_NAMES = ("node_int", "node_float", "leaf_stats", "sample_int", "sample_float", "meta", "params")
# the seven arrays in the njit argument order
TreeArrays = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


@dataclass(frozen=True)
class Leaf:
    """One leaf of the tree: its box and, per action, the statistics of its stored samples.

    Per-action arrays have shape (A,) or (A, d); means are in the state's units, variances in units of
    ``delta_scale`` squared (the units of σ²_sth); entries of actions without samples are NaN.
    """

    node: int
    depth: int
    low: np.ndarray
    high: np.ndarray
    counts: np.ndarray
    mean_delta: np.ndarray
    var_delta: np.ndarray
    mean_reward: np.ndarray
    var_reward: np.ndarray
    terminal_rate: np.ndarray
    plan_count: int
    plan_counts: np.ndarray


def _as_int(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an int, got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return int(value)


def _as_threshold(name: str, value: Any) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a real number, got {value!r}")
    if not value >= 0.0:
        raise ValueError(f"{name} must be >= 0 (inf disables the condition), got {value}")
    return float(value)


def _as_vector(name: str, value: Any, n_dims: int, *, broadcast: bool = False) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be an array of {n_dims} real numbers, got {value!r}") from None
    if broadcast and arr.ndim == 0:
        arr = np.full(n_dims, float(arr))
    if arr.shape != (n_dims,):
        raise ValueError(f"{name} must have shape ({n_dims},), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return np.ascontiguousarray(arr)


class TreeModel:
    """The tree model of section 3.2 (Algorithm 3) over preallocated arrays; see the module docstring for the layout.

    :param n_dims: dimensions d of the continuous state
    :param n_actions: number of discrete actions
    :param low: lower bounds of the state space, shape (d,), finite (the root's box)
    :param high: upper bounds, shape (d,), finite and > low; states outside [low, high] are clipped into it
    :param delta_scale: per-dimension scale of Δi (the Q-grid's cell widths), shape (d,) or a scalar, > 0;
        variances are measured in these units, predictions are returned in the state's units
    :param sample_threshold: N_th of condition 1 (a split needs N_a > N_th)
    :param state_variance_threshold: σ²_sth of condition 2, in units of ``delta_scale`` squared
    :param reward_variance_threshold: σ²_rth of condition 3
    :param split_rule: ``"aom"`` (eq. 7), ``"mor"`` (eq. 19) or ``"uss"`` (eq. 20)
    :param memory: capacity of the FIFO ring of stored samples
    :param max_leaves: the tree stops splitting at this many leaves
    """

    def __init__(
        self,
        n_dims: int,
        n_actions: int,
        low: Sequence[float] | np.ndarray,
        high: Sequence[float] | np.ndarray,
        delta_scale: float | Sequence[float] | np.ndarray,
        sample_threshold: int,
        state_variance_threshold: float,
        reward_variance_threshold: float,
        split_rule: str = "aom",
        memory: int = 50_000,
        max_leaves: int = 4096,
    ) -> None:
        self.n_dims = _as_int("n_dims", n_dims, 1)
        self.n_actions = _as_int("n_actions", n_actions, 1)
        self.low = _as_vector("low", low, self.n_dims)
        self.high = _as_vector("high", high, self.n_dims)
        for d in range(self.n_dims):
            if not (self.high[d] > self.low[d] and np.isfinite(self.high[d] - self.low[d])):
                raise ValueError(f"dimension {d}: high ({self.high[d]}) must be greater than low ({self.low[d]})")
        self.delta_scale = _as_vector("delta_scale", delta_scale, self.n_dims, broadcast=True)
        if np.any(self.delta_scale <= 0.0):
            raise ValueError(f"delta_scale must be > 0 in every dimension, got {self.delta_scale.tolist()}")
        self.sample_threshold = _as_int("sample_threshold", sample_threshold, 0)
        self.state_variance_threshold = _as_threshold("state_variance_threshold", state_variance_threshold)
        self.reward_variance_threshold = _as_threshold("reward_variance_threshold", reward_variance_threshold)
        if not isinstance(split_rule, str):
            raise TypeError(f"split_rule must be a string, got {split_rule!r}")
        if split_rule not in SPLIT_RULES:
            raise ValueError(f"split_rule must be one of {sorted(SPLIT_RULES)}, got {split_rule!r}")
        self.split_rule = split_rule
        self.memory = _as_int("memory", memory, 1)
        self.max_leaves = _as_int("max_leaves", max_leaves, 1)
        self._allocate()

    def _allocate(self) -> None:
        d, a, p = self.n_dims, self.n_actions, 2 * self.max_leaves - 1
        self.node_int = np.zeros((p, PLAN_COUNT_A + 3 * a), dtype=np.int64)
        self.node_int[:, : SPLIT_DIM + 1] = -1
        self.node_int[:, PLAN_COUNT_A + a : PLAN_COUNT_A + 2 * a] = -1
        self.node_float = np.zeros((p, 1 + 2 * d), dtype=np.float64)
        self.leaf_stats = np.zeros((p, a, 4 + 2 * d), dtype=np.float64)
        self.sample_int = np.full((self.memory, 4), -1, dtype=np.int64)
        self.sample_float = np.zeros((self.memory, 2 + 2 * d), dtype=np.float64)
        self.meta = np.zeros(META_SIZE, dtype=np.int64)
        self.params = np.concatenate(
            [[self.sample_threshold, self.state_variance_threshold, self.reward_variance_threshold], self.delta_scale]
        ).astype(np.float64)
        # the root covers the whole state space
        self.node_int[0, PARENT] = -1
        self.node_float[0, BOX_LOW : BOX_LOW + d] = self.low
        self.node_float[0, BOX_LOW + d :] = self.high
        self.meta[N_NODES] = 1
        self.meta[N_LEAVES] = 1
        self.meta[SPLIT_RULE] = SPLIT_RULES[self.split_rule]

    # -- persistence ------------------------------------------------------------------------------------------

    @property
    def config(self) -> dict[str, Any]:
        """The constructor arguments: ``TreeModel.from_arrays(model.arrays(), **model.config)`` rebuilds the model."""
        return {
            "n_dims": self.n_dims,
            "n_actions": self.n_actions,
            "low": self.low.copy(),
            "high": self.high.copy(),
            "delta_scale": self.delta_scale.copy(),
            "sample_threshold": self.sample_threshold,
            "state_variance_threshold": self.state_variance_threshold,
            "reward_variance_threshold": self.reward_variance_threshold,
            "split_rule": self.split_rule,
            "memory": self.memory,
            "max_leaves": self.max_leaves,
        }

    def arrays(self) -> dict[str, np.ndarray]:
        """The model's whole state: the live arrays (not copies), in the njit argument order."""
        return {name: getattr(self, name) for name in ARRAY_NAMES}

    def tree_arrays(self) -> TreeArrays:
        """The seven arrays as a tuple, for ``tree_insert(*model.tree_arrays(), ...)``."""
        return (self.node_int, self.node_float, self.leaf_stats, self.sample_int, self.sample_float, self.meta, self.params)

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, np.ndarray], *, copy: bool = True, **config: Any) -> TreeModel:
        """A model over saved ``arrays`` after checking them against ``config`` and the tree's invariants.

        With ``copy=False`` the model adopts the given arrays (e.g. shared memory); they must then be C-contiguous,
        writeable and of the exact dtype. A damaged set of arrays raises ValueError saying what is wrong.
        """
        model = cls(**config)
        if not isinstance(arrays, Mapping):
            raise TypeError(f"arrays must be a mapping of name -> numpy array, got {type(arrays).__name__}")
        missing = sorted(set(ARRAY_NAMES) - set(arrays))
        extra = sorted(set(arrays) - set(ARRAY_NAMES))
        if missing or extra:
            raise ValueError(f"tree arrays: missing {missing}, unexpected {extra}")
        for name in ARRAY_NAMES:
            setattr(model, name, _adopt(name, arrays[name], getattr(model, name), copy))
        model._check()
        return model

    def _check(self) -> None:
        expected = np.concatenate(
            [[self.sample_threshold, self.state_variance_threshold, self.reward_variance_threshold], self.delta_scale]
        )
        if not np.array_equal(self.params, expected):
            raise ValueError(f"tree arrays: params {self.params.tolist()} differ from the configuration {expected.tolist()}")
        if self.meta[SPLIT_RULE] != SPLIT_RULES[self.split_rule]:
            raise ValueError(f"tree arrays: split rule code {self.meta[SPLIT_RULE]} differs from {self.split_rule!r}")
        for name in ("node_float", "leaf_stats", "sample_float"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"tree arrays: {name} holds NaN or infinite values")
        root = self.node_float[0, BOX_LOW:]
        if not np.array_equal(root, np.concatenate([self.low, self.high])):
            raise ValueError(f"tree arrays: the root's box {root.tolist()} differs from low/high of the configuration")
        code, index = tree_check(
            self.node_int, self.node_float, self.leaf_stats, self.sample_int, self.sample_float, self.meta
        )
        if code != 0:
            raise ValueError("tree arrays: " + _CHECK_MESSAGES[code].format(i=index))

    # -- the operations ---------------------------------------------------------------------------------------

    def _state(self, name: str, state: Any) -> np.ndarray:
        arr = np.ascontiguousarray(state, dtype=np.float64).reshape(-1)
        if arr.shape != (self.n_dims,):
            raise ValueError(f"{name} must have {self.n_dims} entries, got shape {np.shape(state)}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be finite, got {arr.tolist()}")
        return arr

    def _action(self, action: Any) -> int:
        if isinstance(action, (bool, np.bool_)) or not isinstance(action, (int, np.integer)):
            raise TypeError(f"action must be an int in [0, {self.n_actions}), got {action!r}")
        if not 0 <= action < self.n_actions:
            raise ValueError(f"action {action} is outside [0, {self.n_actions})")
        return int(action)

    def _leaf(self, leaf: Any) -> int:
        leaf = int(leaf)
        if not (0 <= leaf < self.meta[N_NODES] and self.node_int[leaf, LEFT] == -1):
            raise ValueError(f"{leaf} is not a leaf of this tree")
        return leaf

    def insert(self, state: Any, action: int, next_state: Any, reward: float, terminal: bool) -> bool:
        """Learn from one real transition (Algorithm 2 step 7); returns whether its leaf was split."""
        s, s_next, a = self._state("state", state), self._state("next_state", next_state), self._action(action)
        if not np.isfinite(reward):
            raise ValueError(f"reward must be finite, got {reward!r}")
        return bool(tree_insert(*self.tree_arrays(), s, a, s_next, float(reward), bool(terminal)))

    def lookup(self, state: Any) -> int:
        """The id of the leaf whose box holds ``state``."""
        return int(tree_lookup(self.node_int, self.node_float, self._state("state", state)))

    def predict(self, state: Any, action: int) -> tuple[bool, np.ndarray, float, bool]:
        """(known, μ (d,) in the state's units, r̄, terminal) for (state, action); known=False: no sample there."""
        mu = np.zeros(self.n_dims)
        known, reward, terminal = tree_predict(
            self.node_int, self.node_float, self.leaf_stats, self.params, self._state("state", state), self._action(action), mu
        )
        return bool(known), mu, float(reward), bool(terminal)

    def count_planning(self, leaf: int, action: int) -> None:
        """Count one planning update from (leaf, action) for eq. 13."""
        tree_count_planning(self.node_int, self._leaf(leaf), self._action(action))

    def split_candidates(self, leaf: int, action: int) -> list[dict[str, float]]:
        """The candidate split values of (leaf, action) with their eq. 11 scores, ignoring condition 1.

        Empty when neither condition 2 nor 3 holds or a group is empty. Keys: dim, value, range, score, valid.
        """
        leaf, action = self._leaf(leaf), self._action(action)
        # conditions 2 and 3 only: tree_split_key with N_th = -1
        params = self.params.copy()
        params[N_TH] = -1.0
        key = tree_split_key(self.leaf_stats, params, leaf, action)
        if key < 0:
            return []
        table = np.empty((self.n_dims * N_SPLIT, 5))
        rows = tree_split_candidates(*self.tree_arrays(), leaf, action, key, table)
        return [
            {
                "dim": int(row[C_DIM]),
                "value": float(row[C_VALUE]),
                "range": float(row[C_RANGE]),
                "score": float(row[C_SCORE]),
                "valid": bool(row[C_VALID]),
            }
            for row in table[: max(rows, 0)]
        ]

    # -- introspection ----------------------------------------------------------------------------------------

    @property
    def n_leaves(self) -> int:
        return int(self.meta[N_LEAVES])

    @property
    def n_nodes(self) -> int:
        return int(self.meta[N_NODES])

    @property
    def depth(self) -> int:
        """Depth of the deepest leaf (the root alone has depth 0)."""
        return int(self.meta[MAX_DEPTH])

    @property
    def n_samples(self) -> int:
        """Samples currently stored (at most ``memory``)."""
        return int(self.meta[RING_SIZE])

    @property
    def n_inserts(self) -> int:
        return int(self.meta[N_INSERTS])

    def leaf_ids(self) -> np.ndarray:
        """Node ids of the leaves, ascending."""
        n = self.n_nodes
        return np.flatnonzero(self.node_int[:n, LEFT] == -1)

    def leaf_box(self, leaf: int) -> tuple[np.ndarray, np.ndarray]:
        leaf, d = self._leaf(leaf), self.n_dims
        return self.node_float[leaf, BOX_LOW : BOX_LOW + d].copy(), self.node_float[leaf, BOX_LOW + d :].copy()

    def leaves(self) -> list[Leaf]:
        """Every leaf with its box and per-action statistics (means in state units, variances in scale units)."""
        d, a = self.n_dims, self.n_actions
        out = []
        for leaf in self.leaf_ids():
            stats = self.leaf_stats[leaf]
            n = stats[:, COUNT]
            with np.errstate(invalid="ignore", divide="ignore"):
                mean = stats[:, SUM_DELTA : SUM_DELTA + d] / n[:, None]
                var = np.maximum(stats[:, SUM_DELTA + d : SUM_DELTA + 2 * d] / n[:, None] - mean**2, 0.0)
                mean_r = stats[:, 1 + 2 * d] / n
                var_r = np.maximum(stats[:, 2 + 2 * d] / n - mean_r**2, 0.0)
                term = stats[:, 3 + 2 * d] / n
            low, high = self.leaf_box(leaf)
            out.append(
                Leaf(
                    node=int(leaf),
                    depth=int(self.node_int[leaf, DEPTH]),
                    low=low,
                    high=high,
                    counts=n.astype(np.int64),
                    mean_delta=mean * self.delta_scale,
                    var_delta=var,
                    mean_reward=mean_r,
                    var_reward=var_r,
                    terminal_rate=term,
                    plan_count=int(self.node_int[leaf, PLAN_COUNT]),
                    plan_counts=self.node_int[leaf, PLAN_COUNT_A : PLAN_COUNT_A + a].copy(),
                )
            )
        return out

    def partition_2d(self, dims: tuple[int, int] = (0, 1)) -> np.ndarray:
        """Leaf boxes projected on two dimensions, (n_leaves, 4): [x_low, y_low, x_high, y_high] (for plotting)."""
        if len(dims) != 2 or not all(isinstance(k, (int, np.integer)) and 0 <= k < self.n_dims for k in dims):
            raise ValueError(f"dims must be two dimensions in [0, {self.n_dims}), got {dims!r}")
        leaves = self.leaf_ids()
        low = self.node_float[leaves, BOX_LOW : BOX_LOW + self.n_dims]
        high = self.node_float[leaves, BOX_LOW + self.n_dims :]
        x, y = dims
        return np.stack([low[:, x], low[:, y], high[:, x], high[:, y]], axis=1)

    def samples(self) -> dict[str, np.ndarray]:
        """Copies of the stored samples, oldest first: state, action, delta (state units), reward, terminal, leaf."""
        n, d = self.n_samples, self.n_dims
        order = np.arange(n) if n < self.memory else (np.arange(n) + self.meta[RING_POS]) % n
        rows = self.sample_float[order]
        return {
            "state": rows[:, :d].copy(),
            "action": self.sample_int[order, S_ACTION].copy(),
            "delta": rows[:, d : 2 * d] * self.delta_scale,
            "reward": rows[:, 2 * d].copy(),
            "terminal": rows[:, 2 * d + 1] > 0.5,
            "leaf": self.sample_int[order, S_LEAF].copy(),
        }

    def __repr__(self) -> str:
        return (
            f"TreeModel(n_dims={self.n_dims}, n_actions={self.n_actions}, split_rule={self.split_rule!r}, "
            f"n_leaves={self.n_leaves}, depth={self.depth}, n_samples={self.n_samples}/{self.memory})"
        )


def _adopt(name: str, value: Any, template: np.ndarray, copy: bool) -> np.ndarray:
    """``value`` checked against the shape and dtype of ``template``; copied unless ``copy`` is False."""
    if not isinstance(value, np.ndarray):
        raise TypeError(f"tree arrays: {name} must be a numpy array, got {type(value).__name__}")
    if value.shape != template.shape:
        raise ValueError(f"tree arrays: {name} has shape {value.shape}, expected {template.shape}")
    if value.dtype != template.dtype:
        raise ValueError(f"tree arrays: {name} has dtype {value.dtype}, expected {template.dtype}")
    if copy:
        return np.array(value, dtype=template.dtype, order="C", copy=True)
    if not (value.flags.c_contiguous and value.flags.writeable):
        raise ValueError(f"tree arrays: {name} must be C-contiguous and writeable to be adopted without a copy")
    return value
