"""The representation seam: how an observation becomes the rows of the algorithms' tables.

A representation maps a point of the state space to the rows that hold its values: one row of the Q-table (and of
every table indexed like it: ΔQ, the Dyna model, the planning counts, ...) for a partition such as the uniform grid
of discrete(·), or several rows with weights for an overlapping code (k tilings of tile coding: Q(s, a) is then
the weighted sum over the active rows). Python code uses :class:`Representation`; compiled code takes its
:meth:`~Representation.kernel` (a StructRef) and calls the two functions below, which each representation
implements for its own StructRef type with ``numba.extending.overload`` (as
``sb3_ertsq.representation.uniform_grid`` does), so a kernel never names a concrete representation:

- :func:`row_of` ``(representation, point) -> row``: the one row of ``point``, for representations with one active
  row per point (``n_active == 1``);
- :func:`active_rows` ``(representation, point, rows, weights) -> count``: the active rows of ``point`` and their
  weights, written into ``rows`` and ``weights`` (each of length ``n_active``).

The Q-function reads and writes Q through four more, given a state both as its grid cell s = discrete(i) and as its
point i (a partition uses the cell, which the env already computed; tile coding the point):

- :func:`q_value` ``(representation, q, cell, point, action)``: Q(s, a);
- :func:`q_values` ``(representation, q, cell, point, out)``: Q(s, ·) into ``out`` (A,);
- :func:`q_max` ``(representation, q, cell, point)``: max_a Q(s, a), the bootstrap of eq. 3;
- :func:`reads_points` ``(representation)``: whether they read the point at all (the grid does not);
- :func:`q_refine` ``(representation, q, first_new, n_nodes)``: the tree model split, adding nodes; the tree's
  partition (``sb3_ertsq.planning.tree_partition``) gives the new leaves their parent's values, others do nothing;
- :func:`q_adjust` ``(representation, q, cell, point, action, current, step)``: Q(s, a) <- ``current`` + ``step``
  where ``current`` is Q(s, a) as :func:`q_value` read it (one entry on a partition; the semi-gradient step spread
  over the active rows for an overlapping code).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np


def row_of(representation: Any, point: np.ndarray) -> int:
    """The table row holding ``point`` under ``representation`` (compiled code; one active row per point)."""
    raise NotImplementedError("row_of runs in compiled code only; from Python use Representation.rows")


def active_rows(representation: Any, point: np.ndarray, rows: np.ndarray, weights: np.ndarray) -> int:
    """The rows active for ``point`` and their weights, written into ``rows`` and ``weights``; returns how many
    (compiled code)."""
    raise NotImplementedError("active_rows runs in compiled code only; from Python use Representation.rows")


def q_value(representation: Any, q: np.ndarray, cell: int, point: np.ndarray, action: int) -> float:
    """Q(s, a) of the state at ``cell`` / ``point`` (compiled code)."""
    raise NotImplementedError("q_value runs in compiled code only; from Python use Representation.action_values")


def q_values(representation: Any, q: np.ndarray, cell: int, point: np.ndarray, out: np.ndarray) -> None:
    """Q(s, ·) of the state at ``cell`` / ``point`` into ``out`` (compiled code)."""
    raise NotImplementedError("q_values runs in compiled code only; from Python use Representation.action_values")


def q_max(representation: Any, q: np.ndarray, cell: int, point: np.ndarray) -> float:
    """max_a Q(s, a) of the state at ``cell`` / ``point`` (compiled code)."""
    raise NotImplementedError("q_max runs in compiled code only; from Python use Representation.action_values")


def q_adjust(
    representation: Any, q: np.ndarray, cell: int, point: np.ndarray, action: int, current: float, step: float
) -> None:
    """Q(s, a) <- ``current`` + ``step``, ``current`` being Q(s, a) as read by :func:`q_value` (compiled code)."""
    raise NotImplementedError("q_adjust runs in compiled code only")


def q_refine(representation: Any, q: np.ndarray, first_new: int, n_nodes: int) -> None:
    """The model's partition gained the nodes ``first_new .. n_nodes - 1``: give their rows their values (a
    representation that is not the model's partition does nothing; compiled code)."""
    raise NotImplementedError("q_refine runs in compiled code only")


def reads_points(representation: Any) -> bool:
    """Whether the Q-functions above read the point (True) or the cell alone (False): a constant of the
    representation's type, so that a model storing cells need not store points for the grid (compiled code)."""
    raise NotImplementedError("reads_points runs in compiled code only; from Python use Representation.reads_points")


class Representation(ABC):
    """Observations -> table rows: what every table of an algorithm is indexed by (module docstring)."""

    @property
    @abstractmethod
    def n_rows(self) -> int:
        """The rows of every table indexed by this representation (the Q-table has ``n_rows`` x actions entries)."""

    @property
    @abstractmethod
    def n_dims(self) -> int:
        """The dimensions of the points it maps."""

    @property
    def n_active(self) -> int:
        """How many rows one point activates (1 for a partition of the space)."""
        return 1

    @abstractmethod
    def kernel(self) -> Any:
        """The StructRef compiled code takes this representation as (for :func:`row_of` and :func:`active_rows`)."""

    @abstractmethod
    def rows(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The active rows of each point of ``points`` (n, d) and their weights: int64 and float64 arrays (n, n_active)."""

    @property
    def reads_points(self) -> bool:
        """Whether Q is read at a state's point (tile coding) rather than at its grid cell alone (the grid)."""
        return True

    def initial_weight(self, initial_q_value: float) -> float:
        """The value of every table entry for which an untouched Q(s, a) is ``initial_q_value`` (a partition: itself)."""
        return initial_q_value

    @abstractmethod
    def action_values(self, q: np.ndarray, points: np.ndarray, cells: np.ndarray) -> np.ndarray:
        """Q(s, ·) of each state (n, A) from the table ``q``, the states given as their ``points`` (n, d) and grid
        ``cells`` (n,): the values compiled code computes, to the bit."""

    def row(self, points: np.ndarray) -> np.ndarray:
        """The one row of each point of ``points`` (n, d), for a representation with one active row per point."""
        if self.n_active != 1:
            raise ValueError(f"{self!r} activates {self.n_active} rows per point; use rows() for their rows and weights")
        return self.rows(points)[0][:, 0]
