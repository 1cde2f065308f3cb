"""Borrowed arrays (sb3_ertsq.core.borrow): the same data without numba's reference counting, and every write kept."""

from __future__ import annotations

import numba as nb
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from numba.core.extending import overload

from sb3_ertsq.core.borrow import borrowed


@nb.njit
def _read(array):
    view = borrowed(array)
    return view.shape, view.strides, view.copy()


@nb.njit(inline="always")
def _bump(array, i):
    array[i] += 1


@nb.njit
def _step(row):
    row[0] += 1.0
    return row[1]


def _add(array, i, value):
    raise NotImplementedError


@overload(_add, inline="always")
def _add_impl(array, i, value):
    def impl(array, i, value):
        array[i] += value

    return impl


@nb.njit(error_model="numpy")
def _writes_between_calls(a, b, i):
    # each write goes through a borrowed array that numba's dead-code elimination must know is the argument's (it
    # runs where an overload is inlined, as the representation seam's are)
    _bump(borrowed(a), i)
    total = 0.0
    for value in borrowed(b):
        total += value
    _add(borrowed(b), i, total)
    return total


@nb.njit(inline="always")
def _step_copy(views, k):
    states, rewards = views
    rewards[k] += 1.0
    return _step(states[k])


@nb.njit
def _loop_of_views(states, rewards, n):
    # what learn_chunk does: the workspaces' views cut once, a view of each copy's state per step, handed to a kernel
    views = (borrowed(states), borrowed(rewards))
    total = 0.0
    for step in range(n):
        total += _step_copy(views, step % states.shape[0])
    return total


@settings(max_examples=30, deadline=None)
@given(hnp.arrays(np.float64, hnp.array_shapes(min_dims=1, max_dims=3, max_side=5)), st.booleans())
def test_a_borrowed_array_is_the_same_array(array, transpose):
    source = array.T if transpose else array  # strided as well as contiguous
    shape, strides, copy = _read(source)
    assert shape == source.shape and strides == source.strides
    np.testing.assert_array_equal(copy, source)


def test_writes_through_borrowed_arrays_are_kept():
    a, b = np.zeros(4, dtype=np.int64), np.arange(4.0)
    assert _writes_between_calls(a, b, 2) == 6.0
    assert a.tolist() == [0, 0, 1, 0] and b.tolist() == [0.0, 1.0, 8.0, 3.0]


def test_views_of_borrowed_arrays_handed_to_kernels_read_and_write_the_arrays():
    # (what the borrowing saves, the atomic reference counts, is measured in docs/benchmarks.md, not here)
    states, rewards = np.arange(12.0).reshape(6, 2), np.zeros(6)
    assert _loop_of_views(states, rewards, 12) == 2 * states[:, 1].sum()
    assert states[:, 0].tolist() == [2.0 * k + 2.0 for k in range(6)] and rewards.tolist() == [2.0] * 6
