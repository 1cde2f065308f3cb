"""discrete(·) of the paper (section 3.1): a uniform grid over a Box, the package's first representation.

Cells are numbered row-major, first dimension most significant, as :class:`gymnasium.wrappers.DiscretizeObservation`
numbers them; a point outside the bounds goes to the edge cell. Each point activates one row, its cell, with weight
1. Compiled code takes the grid as :class:`UniformGridArrays` (its bounds and bins) through the seam's
:func:`~sb3_ertsq.representation.base.row_of` and :func:`~sb3_ertsq.representation.base.active_rows`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numba as nb
import numpy as np
from gymnasium import spaces
from numba.core.extending import overload
from numba.experimental import structref

from sb3_ertsq.core.structs import StructType, define_struct, make_struct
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

# A grid's (low, high) bounds, as the algorithms' ``bounds`` argument takes them
Bounds = tuple[Sequence[float] | np.ndarray, Sequence[float] | np.ndarray]
# The most cells a grid may have (2**40: a Q-table of 8 TB with one action)
MAX_CELLS = 2**40


@nb.njit(cache=True, error_model="numpy")
def cell_of(point: np.ndarray, low: np.ndarray, high: np.ndarray, bins: np.ndarray) -> int:
    """Row-major index of the grid cell holding ``point``; points outside the bounds go to the edge cell."""
    index = 0
    for d in range(point.shape[0]):
        k = int(np.floor((point[d] - low[d]) / (high[d] - low[d]) * bins[d]))
        if k < 0 or point[d] != point[d]:
            k = 0
        elif k >= bins[d]:
            k = bins[d] - 1
        index = index * bins[d] + k
    return index


@nb.njit(cache=True, error_model="numpy")
def cells_of(points: np.ndarray, low: np.ndarray, high: np.ndarray, bins: np.ndarray, out: np.ndarray) -> None:
    """``out[k] = cell_of(points[k])`` for a batch ``points`` of shape (n, d)."""
    for k in range(points.shape[0]):
        out[k] = cell_of(points[k], low, high, bins)


@structref.register
class UniformGridArraysType(StructType):
    pass


class UniformGridArrays(structref.StructRefProxy):
    """A uniform grid as compiled code takes it: ``low`` (d,), ``high`` (d,) float64 and ``bins`` (d,) int64."""


define_struct(UniformGridArrays, UniformGridArraysType, ("low", "high", "bins"))


@overload(row_of, inline="always")
def _grid_row_of(representation: Any, point: Any) -> Any:
    if not isinstance(representation, UniformGridArraysType):
        return None

    def impl(representation: Any, point: Any) -> int:
        return cell_of(point, representation.low, representation.high, representation.bins)

    return impl


@overload(active_rows, inline="always")
def _grid_active_rows(representation: Any, point: Any, rows: Any, weights: Any) -> Any:
    if not isinstance(representation, UniformGridArraysType):
        return None

    def impl(representation: Any, point: Any, rows: Any, weights: Any) -> int:
        # one active row, the cell, with weight 1
        rows[0] = cell_of(point, representation.low, representation.high, representation.bins)
        weights[0] = 1.0
        return 1

    return impl


# The Q-function on the grid: one entry per (cell, action), read at the cell the env computed (the point is not used)


@overload(q_value, inline="always")
def _grid_q_value(representation: Any, q: Any, cell: Any, point: Any, action: Any) -> Any:
    if not isinstance(representation, UniformGridArraysType):
        return None

    def impl(representation: Any, q: Any, cell: Any, point: Any, action: Any) -> float:
        return q[cell, action]

    return impl


@overload(q_values, inline="always")
def _grid_q_values(representation: Any, q: Any, cell: Any, point: Any, out: Any) -> Any:
    if not isinstance(representation, UniformGridArraysType):
        return None

    def impl(representation: Any, q: Any, cell: Any, point: Any, out: Any) -> None:
        for b in range(q.shape[1]):
            out[b] = q[cell, b]

    return impl


@overload(q_max, inline="always")
def _grid_q_max(representation: Any, q: Any, cell: Any, point: Any) -> Any:
    if not isinstance(representation, UniformGridArraysType):
        return None

    def impl(representation: Any, q: Any, cell: Any, point: Any) -> float:
        best = q[cell, 0]
        for b in range(1, q.shape[1]):
            if q[cell, b] > best:
                best = q[cell, b]
        return best

    return impl


@overload(q_adjust, inline="always")
def _grid_q_adjust(representation: Any, q: Any, cell: Any, point: Any, action: Any, current: Any, step: Any) -> Any:
    if not isinstance(representation, UniformGridArraysType):
        return None

    def impl(representation: Any, q: Any, cell: Any, point: Any, action: Any, current: Any, step: Any) -> None:
        q[cell, action] = current + step

    return impl


@overload(q_refine, inline="always")
def _grid_q_refine(representation: Any, q: Any, first_new: Any, n_nodes: Any) -> Any:
    if not isinstance(representation, UniformGridArraysType):
        return None

    def impl(representation: Any, q: Any, first_new: Any, n_nodes: Any) -> None:
        pass  # not the model's partition: a split changes nothing here

    return impl


@overload(reads_points, inline="always")
def _grid_reads_points(representation: Any) -> Any:
    if not isinstance(representation, UniformGridArraysType):
        return None

    def impl(representation: Any) -> bool:
        return False

    return impl


class UniformGrid(Representation):
    """A uniform grid of ``bins[d]`` cells over ``[low[d], high[d]]`` in each dimension d.

    :param bins: number of cells per dimension: one int for all, or one per dimension (each >= 1)
    :param low: lower bounds, shape (d,), finite
    :param high: upper bounds, shape (d,), finite and > low
    """

    def __init__(
        self, bins: int | Sequence[int] | np.ndarray, low: Sequence[float] | np.ndarray, high: Sequence[float] | np.ndarray
    ) -> None:
        low_arr = np.asarray(low, dtype=np.float64).ravel()
        high_arr = np.asarray(high, dtype=np.float64).ravel()
        if low_arr.shape != high_arr.shape or low_arr.size == 0:
            raise ValueError(f"low and high must be non-empty and of the same shape, got {low_arr.shape} and {high_arr.shape}")
        for d in range(low_arr.size):
            if not (np.isfinite(low_arr[d]) and np.isfinite(high_arr[d])):
                raise ValueError(
                    f"dimension {d} has infinite bounds [{low_arr[d]}, {high_arr[d]}]; "
                    "give finite bounds explicitly (bounds=(low, high))"
                )
            if not high_arr[d] > low_arr[d]:
                raise ValueError(f"dimension {d}: high ({high_arr[d]}) must be greater than low ({low_arr[d]})")
        self.low = low_arr
        self.high = high_arr
        self.bins = normalize_bins(bins, low_arr.size)
        # Python ints: the product of large bins overflows int64 silently
        n_cells = math.prod(int(b) for b in self.bins)
        if n_cells > MAX_CELLS:
            raise ValueError(f"bins {self.bins.tolist()} give {n_cells} cells, more than any table can hold ({MAX_CELLS})")
        self.n_cells = n_cells
        # Cell widths, used to express state variations Δi in grid cells (see docs/paper-notes.md).
        self.cell_width = (self.high - self.low) / self.bins

    @property
    def n_dims(self) -> int:
        return int(self.low.size)

    @property
    def n_rows(self) -> int:
        return self.n_cells

    def kernel(self) -> Any:
        """The grid as compiled code takes it (a ``UniformGridArrays`` StructRef; made once)."""
        if getattr(self, "_kernel", None) is None:
            self._kernel = make_struct(UniformGridArrays, {"low": self.low, "high": self.high, "bins": self.bins})
        return self._kernel

    def rows(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        cells = self.cells(points)
        return cells[:, None], np.ones((cells.size, 1))

    @property
    def reads_points(self) -> bool:
        return False

    def action_values(self, q: np.ndarray, points: np.ndarray, cells: np.ndarray) -> np.ndarray:
        return q[cells]

    def __getstate__(self) -> dict[str, Any]:
        # the compiled StructRef is rebuilt where it is needed, never pickled
        return {name: value for name, value in self.__dict__.items() if name != "_kernel"}

    def cell(self, point: np.ndarray) -> int:
        return int(cell_of(np.asarray(point, dtype=np.float64).ravel(), self.low, self.high, self.bins))

    def cells(self, points: np.ndarray) -> np.ndarray:
        points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, self.n_dims)
        out = np.empty(points.shape[0], dtype=np.int64)
        cells_of(points, self.low, self.high, self.bins, out)
        return out

    def cell_bounds(self, cell: int) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper corners of ``cell``."""
        if not 0 <= int(cell) < self.n_cells:
            raise ValueError(f"cell {cell} is outside [0, {self.n_cells})")
        index = np.unravel_index(int(cell), tuple(int(b) for b in self.bins))
        lower = self.low + np.asarray(index) * self.cell_width
        return lower, lower + self.cell_width

    def same_as(self, other: UniformGrid) -> bool:
        return (
            np.array_equal(self.bins, other.bins)
            and np.array_equal(self.low, other.low)
            and np.array_equal(self.high, other.high)
        )

    def __repr__(self) -> str:
        return f"UniformGrid(bins={self.bins.tolist()}, low={self.low.tolist()}, high={self.high.tolist()})"


def normalize_bins(bins: int | Sequence[int] | np.ndarray, n_dims: int) -> np.ndarray:
    """``bins`` as an int64 array of length ``n_dims``; errors name the offending value."""
    if isinstance(bins, (bool, np.bool_)):
        raise TypeError(f"bins must be an int or a sequence of ints, got {bins!r}")
    if isinstance(bins, (int, np.integer)):
        if not 1 <= int(bins) <= MAX_CELLS:
            raise ValueError(f"bins must be in [1, {MAX_CELLS}], got {bins!r}")
        arr = np.full(n_dims, int(bins), dtype=np.int64)
    else:
        try:
            values = list(bins)
        except TypeError:
            raise TypeError(f"bins must be an int or a sequence of ints, got {bins!r}") from None
        if not all(isinstance(b, (int, np.integer)) and not isinstance(b, (bool, np.bool_)) for b in values):
            raise TypeError(f"bins must contain ints, got {bins!r}")
        if len(values) != n_dims:
            raise ValueError(f"bins has {len(values)} entries but the observation has {n_dims} dimensions")
        if not all(1 <= int(b) <= MAX_CELLS for b in values):
            raise ValueError(f"every bins entry must be in [1, {MAX_CELLS}], got {list(values)}")
        arr = np.asarray(values, dtype=np.int64)
    if np.any(arr < 1):
        raise ValueError(f"every bins entry must be >= 1, got {arr.tolist()}")
    return arr


def grid_for_space(
    space: spaces.Space,
    bins: int | Sequence[int] | np.ndarray,
    bounds: tuple[Sequence[float] | np.ndarray, Sequence[float] | np.ndarray] | None = None,
) -> UniformGrid:
    """The grid over a Box ``space``; ``bounds=(low, high)`` overrides the space's (needed for infinite bounds)."""
    if not isinstance(space, spaces.Box):
        raise TypeError(f"discretization needs a Box observation space, got {space}")
    if len(space.shape) != 1:
        raise ValueError(f"discretization needs a flat Box observation space (shape (d,)), got shape {space.shape}")
    if bounds is None:
        return UniformGrid(bins, space.low, space.high)
    try:
        low, high = bounds
    except (TypeError, ValueError):
        raise TypeError(f"bounds must be a pair (low, high), got {bounds!r}") from None
    try:
        low_arr = np.broadcast_to(np.asarray(low, dtype=np.float64), space.shape)
        high_arr = np.broadcast_to(np.asarray(high, dtype=np.float64), space.shape)
    except ValueError:
        raise ValueError(f"bounds must have the observation's shape {space.shape}, got {bounds!r}") from None
    return UniformGrid(bins, low_arr, high_arr)
