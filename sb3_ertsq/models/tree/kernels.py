"""The tree model as compiled code takes it, and its reading operations: lookup and prediction (eqs. 14-17) and the
planning counts of eq. 13.

The tree's StructRef :class:`TreeArrays` holds its seven arrays (``ARRAY_NAMES``; layout in
:mod:`sb3_ertsq.models.tree.layout`) as fields. The functions other code calls (``tree_*``) take the tree whole;
the helpers below them take the arrays they touch. Storing a sample is :mod:`~sb3_ertsq.models.tree.samples`;
splitting, and Update-TreeModel (``tree_insert(tree, state, action, next_state, reward, terminal) -> bool``),
:mod:`~sb3_ertsq.models.tree.split`.

Every function uses ``error_model="numpy"`` (a float division by zero gives inf/nan instead of raising): with
Python's error model numba keeps an atomic reference-count increment and decrement of every array argument on each
call. Small array-taking helpers are ``inline="always"`` for the same reason: a call that LLVM does not inline costs
that reference counting (~10 ns an array) on the per-step path.
"""

from __future__ import annotations

from typing import Any

import numba as nb
import numpy as np
from numba.experimental import structref

from sb3_ertsq.core.structs import StructType, define_struct
from sb3_ertsq.models.tree.layout import (
    ARRAY_NAMES,
    BOX_LOW,
    COUNT,
    DELTA_SCALE,
    LEFT,
    PLAN_COUNT,
    PLAN_COUNT_A,
    RIGHT,
    SPLIT_DIM,
    SPLIT_VALUE,
    SUM_DELTA,
    box_high_col,
    sum_reward_col,
    sum_terminal_col,
)


@structref.register
class TreeArraysType(StructType):
    pass


class TreeArrays(structref.StructRefProxy):
    """The tree model as compiled code takes it: its seven arrays (:mod:`sb3_ertsq.models.tree.layout`) as fields."""


define_struct(TreeArrays, TreeArraysType, ARRAY_NAMES)

# ---------------------------------------------------------------------------------------------------------------
# Lookup and prediction (eq. 14-17)
# ---------------------------------------------------------------------------------------------------------------


@nb.njit(cache=True, error_model="numpy", inline="always")
def descend(node_int: np.ndarray, node_float: np.ndarray, node: int, point: np.ndarray) -> int:
    """The leaf under ``node`` whose box holds ``point``: go left when ``point[split_dim] <= split_value``."""
    while node_int[node, LEFT] >= 0:
        if point[node_int[node, SPLIT_DIM]] <= node_float[node, SPLIT_VALUE]:
            node = node_int[node, LEFT]
        else:
            node = node_int[node, RIGHT]
    return node


@nb.njit(cache=True, error_model="numpy", inline="always")
def tree_descend(tree: Any, node: int, point: np.ndarray) -> int:
    """The leaf under ``node`` whose box holds ``point`` (from the root: ``node = 0``)."""
    return descend(tree.node_int, tree.node_float, node, point)


@nb.njit(cache=True, error_model="numpy")
def tree_lookup(tree: Any, state: np.ndarray) -> int:
    """The leaf whose box holds ``state``, from the root. O(depth)."""
    return descend(tree.node_int, tree.node_float, 0, state)


@nb.njit(cache=True, error_model="numpy", inline="always")
def predict_leaf(
    leaf_stats: np.ndarray, params: np.ndarray, leaf: int, action: int, mu_out: np.ndarray
) -> tuple[bool, float, bool]:
    """:func:`tree_predict_leaf` on the tree's arrays ``leaf_stats`` and ``params``."""
    n_dims = mu_out.shape[0]
    n = leaf_stats[leaf, action, COUNT]
    if n <= 0.0:
        for d in range(n_dims):
            mu_out[d] = 0.0
        return False, 0.0, False
    # eq. 5, back in the units of the state: μ * delta_scale
    for d in range(n_dims):
        mu_out[d] = leaf_stats[leaf, action, SUM_DELTA + d] / n * params[DELTA_SCALE + d]
    reward = leaf_stats[leaf, action, sum_reward_col(n_dims)] / n
    terminal = leaf_stats[leaf, action, sum_terminal_col(n_dims)] / n > 0.5
    return True, reward, terminal


@nb.njit(cache=True, error_model="numpy", inline="always")
def predict_next(
    leaf_stats: np.ndarray,
    params: np.ndarray,
    node_float: np.ndarray,
    leaf: int,
    action: int,
    state: np.ndarray,
    mu_out: np.ndarray,
    next_out: np.ndarray,
) -> tuple[bool, float, bool]:
    """:func:`tree_predict_next` on the tree's arrays ``leaf_stats``, ``params`` and ``node_float``."""
    known, reward, terminal = predict_leaf(leaf_stats, params, leaf, action, mu_out)
    if known:
        n_dims = state.shape[0]
        for d in range(n_dims):
            next_out[d] = min(max(state[d] + mu_out[d], node_float[0, BOX_LOW + d]), node_float[0, box_high_col(n_dims) + d])
    return known, reward, terminal


@nb.njit(cache=True, error_model="numpy")
def tree_predict_leaf(tree: Any, leaf: int, action: int, mu_out: np.ndarray) -> tuple[bool, float, bool]:
    """(known, r̄, terminal) of (leaf, action); ``mu_out`` (d,) receives μ_a^i in the state's units (eq. 14-15).

    ``known`` is False when the leaf stores no sample of ``action`` (``mu_out`` is then zero); terminal is
    predicted when more than half of the leaf's samples of ``action`` were terminal.
    """
    return predict_leaf(tree.leaf_stats, tree.params, leaf, action, mu_out)


@nb.njit(cache=True, error_model="numpy", inline="always")
def tree_predict_next(
    tree: Any, leaf: int, action: int, state: np.ndarray, mu_out: np.ndarray, next_out: np.ndarray
) -> tuple[bool, float, bool]:
    """eq. 14-17 for ``state`` in ``leaf``: (known, r̄, terminal) as :func:`tree_predict_leaf`, and in ``next_out``
    (d,) the predicted next state i_{t+1} = i_t + μ, kept inside the root's box (the state space)."""
    return predict_next(tree.leaf_stats, tree.params, tree.node_float, leaf, action, state, mu_out, next_out)


@nb.njit(cache=True, error_model="numpy")
def tree_predict(tree: Any, state: np.ndarray, action: int, mu_out: np.ndarray) -> tuple[bool, float, bool]:
    """:func:`tree_lookup` then :func:`tree_predict_leaf`: the next state is ``state + mu_out`` (eq. 17)."""
    return tree_predict_leaf(tree, tree_lookup(tree, state), action, mu_out)


@nb.njit(cache=True, error_model="numpy", inline="always")
def count_planning(node_int: np.ndarray, leaf: int, action: int) -> None:
    """:func:`tree_count_planning` on the tree's array ``node_int``."""
    node_int[leaf, PLAN_COUNT] += 1
    node_int[leaf, PLAN_COUNT_A + action] += 1


@nb.njit(cache=True, error_model="numpy")
def tree_count_planning(tree: Any, leaf: int, action: int) -> None:
    """One more planning update from ``leaf`` with ``action``: C_Node(i) and C_Node(i,a) of eq. 13."""
    count_planning(tree.node_int, leaf, action)


# ---------------------------------------------------------------------------------------------------------------
# Storing a sample (Algorithm 3 steps 1-4) into the FIFO ring and the per-(leaf, action) lists and sums
# ---------------------------------------------------------------------------------------------------------------


# ---------------------------------------------------------------------------------------------------------------
# Split conditions (section 3.2) and classification (Fig. 4)
# ---------------------------------------------------------------------------------------------------------------


# ---------------------------------------------------------------------------------------------------------------
# Candidate split values (eq. 7, 19, 20) and their scores (eq. 8-11)
# ---------------------------------------------------------------------------------------------------------------


# ---------------------------------------------------------------------------------------------------------------
# The split and the insert (Algorithm 3)
# ---------------------------------------------------------------------------------------------------------------
