"""Structural invariants of the tree model's arrays: what ``TreeModel.from_arrays`` checks before it accepts them.

A loaded or shared set of arrays is accepted only when it is a sound tree (children pairs, boxes cut at the splits,
planning counts), every stored sample sits in the leaf whose box holds it and in that leaf's list, and every leaf's
sums equal a fresh summation of its samples. :func:`tree_check` returns the first broken invariant as an error code
and an index; :data:`CHECK_MESSAGES` says what each code means. Layout: :mod:`sb3_ertsq.models.tree.layout`.
"""

from __future__ import annotations

from typing import Any

import numba as nb
import numpy as np

from sb3_ertsq.models.tree.kernels import descend
from sb3_ertsq.models.tree.layout import (
    BOX_LOW,
    COUNT,
    DEPTH,
    LEFT,
    MAX_DEPTH,
    N_INSERTS,
    N_LEAVES,
    N_NODES,
    PARENT,
    PLAN_COUNT,
    PLAN_COUNT_A,
    RIGHT,
    RING_POS,
    RING_SIZE,
    S_ACTION,
    S_LEAF,
    S_NEXT,
    S_PREV,
    S_STATE,
    SPLIT_DIM,
    SPLIT_VALUE,
    box_high_col,
    evictions_col,
    head_col,
    s_delta_col,
    s_terminal_col,
)
from sb3_ertsq.models.tree.samples import _accumulate

CHECK_MESSAGES = {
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
        if not (0 <= dim < n_dims and node_float[i, BOX_LOW + dim] < value < node_float[i, box_high_col(n_dims) + dim]):
            return 4, i
        for child in (left, right):
            if node_int[child, PARENT] != i or node_int[child, DEPTH] != node_int[i, DEPTH] + 1:
                return 3, child
            box = node_float[i, BOX_LOW:].copy()
            # the left child's box_high, the right child's box_low, is the split value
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
            slot, prev, length = node_int[i, head_col(n_actions) + action], -1, 0
            if (not is_leaf and slot != -1) or node_int[i, evictions_col(n_actions) + action] < 0:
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
                _accumulate(fresh, 0, 0, sample_float, slot, 1.0)
                magnitude += 1.0 + np.abs(sample_float[slot, s_delta_col(n_dims) :]).sum() ** 2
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
        state = sample_float[slot, S_STATE : S_STATE + n_dims]
        if not (0 <= leaf < meta[N_NODES] and 0 <= action < n_actions):
            return 8, slot
        inside = np.all(state >= node_float[0, BOX_LOW : box_high_col(n_dims)]) and np.all(
            state <= node_float[0, box_high_col(n_dims) :]
        )
        if not inside or descend(node_int, node_float, 0, state) != leaf:
            return 8, slot
        flag = sample_float[slot, s_terminal_col(n_dims)]
        if flag != 0.0 and flag != 1.0:
            return 13, slot
    return 0, -1


@nb.njit(cache=True, error_model="numpy")
def _check_unused(node_int: np.ndarray, node_float: np.ndarray, leaf_stats: np.ndarray, meta: np.ndarray) -> int:
    """The first unused node slot that is not blank, or -1."""
    n_actions = leaf_stats.shape[1]
    for i in range(meta[N_NODES], node_int.shape[0]):
        blank_ints = (
            np.all(node_int[i, : SPLIT_DIM + 1] == -1)
            and np.all(node_int[i, DEPTH : head_col(n_actions)] == 0)
            and np.all(node_int[i, head_col(n_actions) : evictions_col(n_actions)] == -1)
            and np.all(node_int[i, evictions_col(n_actions) :] == 0)
        )
        if not blank_ints or np.any(node_float[i] != 0.0) or np.any(leaf_stats[i] != 0.0):
            return i
    return -1


@nb.njit(cache=True, error_model="numpy")
def tree_check(tree: Any) -> tuple[int, int]:
    """(error code, index) of the first broken structural invariant, (0, -1) when the tree's arrays are a sound tree."""
    node_int, node_float, leaf_stats = tree.node_int, tree.node_float, tree.leaf_stats
    sample_int, sample_float, meta = tree.sample_int, tree.sample_float, tree.meta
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
