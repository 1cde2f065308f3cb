"""Borrowed arrays and structs (sb3_ertsq.core.borrow): the same data without numba's reference counting, and every
write kept."""

from __future__ import annotations

import pickle

import numba as nb
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from numba.core import types
from numba.core.errors import NumbaError
from numba.core.extending import intrinsic, overload
from numba.experimental import structref

from sb3_ertsq.core.borrow import BorrowedStruct, borrowed, borrowed_struct_type
from sb3_ertsq.core.structs import StructType, define_struct, make_struct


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


# -- borrowed structs -----------------------------------------------------------------------------------------------


@structref.register
class _InnerType(StructType):
    pass


class _Inner(structref.StructRefProxy):
    pass


define_struct(_Inner, _InnerType, ("x",))


@structref.register
class _OuterType(StructType):
    pass


class _Outer(structref.StructRefProxy):
    pass


define_struct(_Outer, _OuterType, ("q", "inner", "counts"))


def _outer(n=4):
    inner = make_struct(_Inner, {"x": np.zeros(n)})
    return make_struct(_Outer, {"q": np.zeros((n, 2)), "inner": inner, "counts": np.zeros(n, dtype=np.int64)})


@intrinsic
def _has_memory_record(typingctx, array):
    # whether numba counts the references of this array value: its memory record is not null
    def codegen(context, builder, signature, args):
        meminfo = context.make_array(array)(context, builder, value=args[0]).meminfo
        return builder.icmp_unsigned(
            "!=", builder.ptrtoint(meminfo, context.get_value_type(types.intp)), context.get_constant(types.intp, 0)
        )

    return types.boolean(array), codegen


@nb.njit
def _records(a):
    b = borrowed(a)
    return _has_memory_record(a.q), _has_memory_record(b.q), _has_memory_record(b.inner.x), _has_memory_record(a.inner.x)


@nb.njit
def _learn(b, k, value):
    # a kernel that a borrowed struct is handed to, not inlined: it reads and writes the fields, nested ones too
    b.q[k, 0] += value
    b.inner.x[k] += b.q[k, 0]
    b.counts[k] += 1
    return b.q.shape[0]


@nb.njit
def _loop(a, n):
    a = borrowed(a)
    rows = 0
    for step in range(n):
        rows += _learn(a, step % a.q.shape[0], 1.0)
    return rows


@nb.njit
def _contents(a):
    return a.q.copy(), a.inner.x.copy(), a.counts.copy()


@nb.njit
def _write_field(a):
    b = borrowed(a)
    b.counts = np.zeros(3, dtype=np.int64)


def _kind(struct):
    raise NotImplementedError


@overload(_kind)
def _kind_impl(struct):
    # dispatch on the StructRef's type class, as the representation seam's overloads do
    if isinstance(struct, _InnerType):
        return lambda struct: 1
    if isinstance(struct, _OuterType):
        return lambda struct: 2
    return None


@nb.njit
def _kinds(a):
    b = borrowed(a)
    return _kind(a), _kind(b), _kind(b.inner)


def test_the_fields_of_a_borrowed_struct_are_borrowed_arrays():
    a = _outer()
    # the StructRef's own field is counted; the borrowed struct's fields, nested ones too, are not
    assert _records(a) == (True, False, False, True)


def test_a_borrowed_struct_handed_to_kernels_reads_and_writes_the_structs_arrays():
    a = _outer(4)
    assert _loop(a, 10) == 40
    q, x, counts = _contents(a)
    assert counts.tolist() == [3, 3, 2, 2]
    assert q[:, 0].tolist() == [3.0, 3.0, 2.0, 2.0] and q[:, 1].tolist() == [0.0] * 4
    assert x.tolist() == [6.0, 6.0, 3.0, 3.0]  # 1 + 2 + 3 and 1 + 2


def test_a_borrowed_struct_type_is_its_structs_type_class_and_pickles():
    struct_type = nb.typeof(_outer())
    borrowed_type = borrowed_struct_type(struct_type)
    assert isinstance(borrowed_type, BorrowedStruct) and isinstance(borrowed_type, _OuterType)
    assert borrowed_type != struct_type and borrowed_struct_type(borrowed_type) is borrowed_type
    # numba's cache index pickles the types of the signatures it holds
    assert pickle.loads(pickle.dumps(borrowed_type)) is borrowed_type
    assert _kinds(_outer()) == (2, 2, 1)


def test_writing_a_field_of_a_borrowed_struct_is_refused():
    with pytest.raises(NumbaError, match="'counts' of a borrowed struct is read-only"):
        _write_field(_outer())
