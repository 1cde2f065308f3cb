"""The representation seam: observation -> table rows, the same from Python and from compiled code."""

from __future__ import annotations

import pickle
from typing import Any

import numba as nb
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_ertsq.representation.base import active_rows, row_of
from sb3_ertsq.representation.tile_coding import TileCoding
from sb3_ertsq.representation.uniform_grid import UniformGrid


@nb.njit(cache=False)
def compiled_rows(representation: Any, points: np.ndarray, width: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """row_of and active_rows of every point, called the way the kernels call them."""
    n = points.shape[0]
    single = np.empty(n, dtype=np.int64)
    rows = np.empty((n, width), dtype=np.int64)
    weights = np.empty((n, width))
    counts = np.empty(n, dtype=np.int64)
    for k in range(n):
        single[k] = row_of(representation, points[k])
        counts[k] = active_rows(representation, points[k], rows[k], weights[k])
    return single, np.stack((rows[:, 0], counts)), weights


@st.composite
def grids_and_points(draw: Any) -> tuple[UniformGrid, np.ndarray]:
    """A random grid (1-4 dims) and points in and around its bounds."""
    n_dims = draw(st.integers(1, 4))
    bins = [draw(st.integers(1, 12)) for _ in range(n_dims)]
    low = np.array([draw(st.floats(-100, 100)) for _ in range(n_dims)])
    width = np.array([draw(st.floats(1e-3, 100)) for _ in range(n_dims)])
    grid = UniformGrid(bins, low, low + width)
    rows = draw(st.lists(st.lists(st.floats(-0.5, 1.5), min_size=n_dims, max_size=n_dims), min_size=1, max_size=20))
    return grid, grid.low + np.array(rows) * (grid.high - grid.low)


@settings(max_examples=150, deadline=None)
@given(grids_and_points())
def test_the_grid_maps_a_point_to_one_row_of_weight_one_everywhere(case: tuple[UniformGrid, np.ndarray]) -> None:
    """Compiled row_of and active_rows, and Python's rows() and row(), agree with the grid's cell: one active row,
    weight 1, inside [0, n_rows)."""
    grid, points = case
    single, (first, counts), weights = compiled_rows(grid.kernel(), points, grid.n_active)
    rows, python_weights = grid.rows(points)
    cells = grid.cells(points)
    assert grid.n_active == 1 and grid.n_rows == grid.n_cells
    np.testing.assert_array_equal(single, cells)
    np.testing.assert_array_equal(first, cells)
    np.testing.assert_array_equal(counts, 1)
    np.testing.assert_array_equal(weights, 1.0)
    np.testing.assert_array_equal(rows[:, 0], cells)
    np.testing.assert_array_equal(python_weights, 1.0)
    np.testing.assert_array_equal(grid.row(points), cells)
    assert np.all((cells >= 0) & (cells < grid.n_rows))


def test_the_upper_bound_is_in_the_last_cell() -> None:
    grid = UniformGrid([4, 3], [0.0, 0.0], [1.0, 1.0])
    single, _, _ = compiled_rows(grid.kernel(), np.array([[1.0, 1.0], [0.0, 1.0], [2.0, -3.0]]), 1)
    assert single.tolist() == [11, 2, 9]


def test_a_grid_pickles_without_its_compiled_form() -> None:
    """The planner process receives the representation pickled: the StructRef is rebuilt there, not sent."""
    grid = UniformGrid(5, [0.0, -1.0], [1.0, 1.0])
    grid.kernel()
    copy = pickle.loads(pickle.dumps(grid))
    assert copy.same_as(grid) and "_kernel" not in copy.__dict__
    points = np.array([[0.5, 0.5], [0.99, -0.99]])
    np.testing.assert_array_equal(compiled_rows(copy.kernel(), points, 1)[0], grid.cells(points))


def test_a_representation_of_several_rows_gives_rows_and_weights_not_one_row() -> None:
    tilings = TileCoding(2, 4, [0.0], [1.0])
    rows, weights = tilings.rows(np.array([[0.2], [0.9]]))
    # tiling 0 (no offset) in tiles 0 and 3, tiling 1 (half a tile on) in 1 and 4, numbered after tiling 0's 5 tiles
    assert rows.tolist() == [[0, 6], [3, 9]] and weights.tolist() == [[1.0, 1.0], [1.0, 1.0]]
    with pytest.raises(ValueError, match="activates 2 rows per point; use rows"):
        tilings.row(np.array([[0.2]]))


def test_python_cannot_call_the_compiled_interface() -> None:
    with pytest.raises(NotImplementedError, match="compiled code only"):
        row_of(UniformGrid(2, [0.0], [1.0]), np.array([0.5]))
