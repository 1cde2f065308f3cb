"""The layout of the tree model's seven arrays (section 3.2): every column named once.

d = state dimensions, A = actions, M = ``memory`` (stored samples), P = ``2 * max_leaves - 1`` node slots.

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
- ``params`` (4 + d,) float64: ``[N_th, σ²_sth, σ²_rth, delta_scale (d), σ²_tth]`` (σ²_tth, the threshold of our
  terminal condition, was appended after the first files were written: older files gain it, as inf, on load).

Columns after a block of d (or A) entries depend on d (or A): they are the small functions below, inlined by numba.
"""

from __future__ import annotations

import numba as nb

ARRAY_NAMES = ("node_int", "node_float", "leaf_stats", "sample_int", "sample_float", "meta", "params")

# node_int columns
LEFT, RIGHT, PARENT, SPLIT_DIM, DEPTH, PLAN_COUNT, PLAN_COUNT_A = 0, 1, 2, 3, 4, 5, 6
N_NODE_INT_FIXED = PLAN_COUNT_A
# node_float columns
SPLIT_VALUE, BOX_LOW = 0, 1
# leaf_stats columns
COUNT, SUM_DELTA = 0, 1
N_LEAF_STATS_FIXED = 4
# sample_int columns
S_LEAF, S_ACTION, S_PREV, S_NEXT = 0, 1, 2, 3
N_SAMPLE_INT = 4
# sample_float columns
S_STATE = 0
# meta entries
N_NODES, N_LEAVES, MAX_DEPTH, RING_POS, RING_SIZE, N_INSERTS, SPLIT_RULE = 0, 1, 2, 3, 4, 5, 6
META_SIZE = 7
# params entries: thresholds, then delta_scale (d), then σ²_tth (sigma2_tth_col)
N_TH, SIGMA2_STH, SIGMA2_RTH, DELTA_SCALE = 0, 1, 2, 3
N_PARAMS_FIXED = 4

SPLIT_RULES = {"aom": 0, "mor": 1, "uss": 2}
AOM, MOR, USS = 0, 1, 2
# eq. 20: N_split, the number of uniform split values per dimension
N_SPLIT = 3
# columns of the candidate table of tree_split_candidates
C_DIM, C_VALUE, C_RANGE, C_SCORE, C_VALID = 0, 1, 2, 3, 4
N_CANDIDATE_COLUMNS = 5


@nb.njit(cache=True, inline="always")
def head_col(n_actions: int) -> int:
    """node_int: the first column of ``head_a``."""
    return PLAN_COUNT_A + n_actions


@nb.njit(cache=True, inline="always")
def evictions_col(n_actions: int) -> int:
    """node_int: the first column of ``evictions_a``."""
    return PLAN_COUNT_A + 2 * n_actions


@nb.njit(cache=True, inline="always")
def box_high_col(n_dims: int) -> int:
    """node_float: the first column of ``box_high``."""
    return BOX_LOW + n_dims


@nb.njit(cache=True, inline="always")
def sum_delta_sq_col(n_dims: int) -> int:
    """leaf_stats: the first column of ΣΔi²."""
    return SUM_DELTA + n_dims


@nb.njit(cache=True, inline="always")
def sum_reward_col(n_dims: int) -> int:
    """leaf_stats: Σr."""
    return SUM_DELTA + 2 * n_dims


@nb.njit(cache=True, inline="always")
def sum_reward_sq_col(n_dims: int) -> int:
    """leaf_stats: Σr²."""
    return SUM_DELTA + 2 * n_dims + 1


@nb.njit(cache=True, inline="always")
def sum_terminal_col(n_dims: int) -> int:
    """leaf_stats: Σterminal."""
    return SUM_DELTA + 2 * n_dims + 2


@nb.njit(cache=True, inline="always")
def sigma2_tth_col(n_dims: int) -> int:
    """params: σ²_tth, the terminal-flag variance above which a leaf splits (our extension; inf = off)."""
    return DELTA_SCALE + n_dims


@nb.njit(cache=True, inline="always")
def s_delta_col(n_dims: int) -> int:
    """sample_float: the first column of Δi / delta_scale."""
    return S_STATE + n_dims


@nb.njit(cache=True, inline="always")
def s_reward_col(n_dims: int) -> int:
    """sample_float: r."""
    return S_STATE + 2 * n_dims


@nb.njit(cache=True, inline="always")
def s_terminal_col(n_dims: int) -> int:
    """sample_float: the terminal flag (0 or 1)."""
    return S_STATE + 2 * n_dims + 1
