"""The tree model's partition as the Q representation: one Q(·, a) per leaf of the tree (variable resolution).

The tree methods' model splits the state space where the sampled dynamics differ (section 3.2); the leaves are a
partition of the state space that is fine where the dynamics change quickly and coarse where they do not. With
``policy_kwargs={"representation": "tree_partition"}`` Q is kept per leaf: a point's one row is the leaf holding it
(the tree's own descent, eq. 14), with weight 1. The rows are the tree's node slots (2 · max_leaves - 1), so the
table never grows while learning.

**Splits.** When a leaf splits into two children (Algorithm 3), each child starts from its parent's Q values: the
parent's Q(·, a) is the estimate over the whole box the children now share, the best value either half has before
any update tells them apart, and it leaves the greedy policy unchanged at the split (restarting the children from
``initial_q_value`` would forget what the leaf had learnt, and make the policy jump wherever the tree refines).
The compiled step calls :func:`~sb3_ertsq.representation.base.q_refine` after every model update that added
nodes; the parent's row stays (an internal node is never read again).

Only the tree methods learn with it, with ``planner="inline"``: the partition is the model's, and a planner
process changes it while the learner acts (docs/representations.md).
"""

from __future__ import annotations

from typing import Any

import numba as nb
import numpy as np
from numba.core.extending import overload
from numba.experimental import structref

from sb3_ertsq.core.structs import StructType, define_struct, make_struct
from sb3_ertsq.models.tree.kernels import descend
from sb3_ertsq.models.tree.layout import PARENT
from sb3_ertsq.representation.base import (
    Representation,
    active_rows,
    q_adjust,
    q_max,
    q_refine,
    q_value,
    q_values,
    reads_points,
    row_of,
)


@structref.register
class TreePartitionArraysType(StructType):
    pass


class TreePartitionArrays(structref.StructRefProxy):
    """The tree's partition as compiled code takes it: the live tree's ``node_int`` and ``node_float``."""


define_struct(TreePartitionArrays, TreePartitionArraysType, ("node_int", "node_float"))


@nb.njit(cache=True, error_model="numpy")
def leaves_of(node_int: np.ndarray, node_float: np.ndarray, points: np.ndarray, out: np.ndarray) -> None:
    """``out[n]``: the leaf holding ``points[n]`` (the tree's descent from the root)."""
    for n in range(points.shape[0]):
        out[n] = descend(node_int, node_float, 0, points[n])


@nb.njit(cache=True, error_model="numpy", inline="always")
def _leaf(representation: Any, point: np.ndarray) -> int:
    return descend(representation.node_int, representation.node_float, 0, point)


@overload(row_of)
def _partition_row_of(representation: Any, point: Any) -> Any:
    if not isinstance(representation, TreePartitionArraysType):
        return None

    def impl(representation: Any, point: Any) -> int:
        return _leaf(representation, point)

    return impl


@overload(active_rows)
def _partition_active_rows(representation: Any, point: Any, rows: Any, weights: Any) -> Any:
    if not isinstance(representation, TreePartitionArraysType):
        return None

    def impl(representation: Any, point: Any, rows: Any, weights: Any) -> int:
        rows[0] = _leaf(representation, point)
        weights[0] = 1.0
        return 1

    return impl


@overload(q_value)
def _partition_q_value(representation: Any, q: Any, cell: Any, point: Any, action: Any) -> Any:
    if not isinstance(representation, TreePartitionArraysType):
        return None

    def impl(representation: Any, q: Any, cell: Any, point: Any, action: Any) -> float:
        return q[_leaf(representation, point), action]

    return impl


@overload(q_values)
def _partition_q_values(representation: Any, q: Any, cell: Any, point: Any, out: Any) -> Any:
    if not isinstance(representation, TreePartitionArraysType):
        return None

    def impl(representation: Any, q: Any, cell: Any, point: Any, out: Any) -> None:
        leaf = _leaf(representation, point)
        for b in range(q.shape[1]):
            out[b] = q[leaf, b]

    return impl


@overload(q_max)
def _partition_q_max(representation: Any, q: Any, cell: Any, point: Any) -> Any:
    if not isinstance(representation, TreePartitionArraysType):
        return None

    def impl(representation: Any, q: Any, cell: Any, point: Any) -> float:
        leaf = _leaf(representation, point)
        best = q[leaf, 0]
        for b in range(1, q.shape[1]):
            if q[leaf, b] > best:
                best = q[leaf, b]
        return best

    return impl


@overload(q_adjust)
def _partition_q_adjust(representation: Any, q: Any, cell: Any, point: Any, action: Any, current: Any, step: Any) -> Any:
    if not isinstance(representation, TreePartitionArraysType):
        return None

    def impl(representation: Any, q: Any, cell: Any, point: Any, action: Any, current: Any, step: Any) -> None:
        q[_leaf(representation, point), action] = current + step

    return impl


@overload(q_refine)
def _partition_q_refine(representation: Any, q: Any, first_new: Any, n_nodes: Any) -> Any:
    if not isinstance(representation, TreePartitionArraysType):
        return None

    def impl(representation: Any, q: Any, first_new: Any, n_nodes: Any) -> None:
        # new nodes in the order they were made: a parent is always older than its children (module docstring)
        for node in range(first_new, n_nodes):
            parent = representation.node_int[node, PARENT]
            for b in range(q.shape[1]):
                q[node, b] = q[parent, b]

    return impl


@overload(reads_points, inline="always")
def _partition_reads_points(representation: Any) -> Any:
    if not isinstance(representation, TreePartitionArraysType):
        return None

    def impl(representation: Any) -> bool:
        return True

    return impl


class TreePartition(Representation):
    """Q per leaf of the tree model (module docstring): ``2 · max_leaves - 1`` rows, bound to the live tree.

    :param max_leaves: the tree's ``max_leaves`` (its node slots are the rows)
    :param n_dims: the state's dimensions
    """

    def __init__(self, max_leaves: int, n_dims: int) -> None:
        if isinstance(max_leaves, bool) or not isinstance(max_leaves, (int, np.integer)) or max_leaves < 1:
            raise ValueError(f"the tree partition needs the tree's max_leaves (an int >= 1), got {max_leaves!r}")
        self.max_leaves = int(max_leaves)
        self._n_dims = int(n_dims)
        self._tree: tuple[np.ndarray, np.ndarray] | None = None

    def bind(self, node_int: np.ndarray, node_float: np.ndarray) -> None:
        """Read the partition from these live tree arrays (the model's ``tree`` component)."""
        if node_int.shape[0] != self.n_rows:
            raise ValueError(f"the tree has {node_int.shape[0]} node slots, the partition {self.n_rows} rows")
        self._tree = (node_int, node_float)
        self._kernel = None

    def _arrays(self) -> tuple[np.ndarray, np.ndarray]:
        if self._tree is None:
            raise RuntimeError("the tree partition is not bound to a tree yet (the tree algorithm binds it)")
        return self._tree

    @property
    def n_rows(self) -> int:
        return 2 * self.max_leaves - 1

    @property
    def n_dims(self) -> int:
        return self._n_dims

    def kernel(self) -> Any:
        """The partition as compiled code takes it (a ``TreePartitionArrays`` StructRef over the live tree)."""
        if getattr(self, "_kernel", None) is None:
            node_int, node_float = self._arrays()
            self._kernel = make_struct(TreePartitionArrays, {"node_int": node_int, "node_float": node_float})
        return self._kernel

    def rows(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        node_int, node_float = self._arrays()
        points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, self.n_dims)
        leaves = np.empty(points.shape[0], dtype=np.int64)
        leaves_of(node_int, node_float, points, leaves)
        return leaves[:, None], np.ones((leaves.size, 1))

    def action_values(self, q: np.ndarray, points: np.ndarray, cells: np.ndarray) -> np.ndarray:
        return q[self.rows(points)[0][:, 0]]

    def __getstate__(self) -> dict[str, Any]:
        # the live arrays are the model's: bound again where the model is rebuilt
        return {**{k: v for k, v in self.__dict__.items() if k != "_kernel"}, "_tree": None}

    def __repr__(self) -> str:
        return f"TreePartition(max_leaves={self.max_leaves}, n_dims={self.n_dims})"
