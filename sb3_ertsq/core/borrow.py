"""Borrowed arrays: a view of an array that numba does not reference-count, for the compiled hot loops.

Numba counts the references of every array a compiled function holds, with an atomic increment and decrement of its
memory record (``NRT_incref`` / ``NRT_decref``) around each view taken and each variable an inlined function binds.
Its pruning pass removes the pairs only where no other decrement lies between them; in a loop whose body takes views
(a copy's state, its generator) and calls kernels, few are removed. In ``learn_chunk`` that was about a third of
QLearning's time per step: ~17 atomic operations for the env step alone, measured by counting them under gdb.

``borrowed(array)`` returns the same array (data, shape, strides) without its memory record; numba skips counting for
such an array (a null check), and every view of it is borrowed too. It is safe only while the original stays alive
and unmoved: use it on arrays a function's arguments hold, inside that function, and never store or return the
result.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numba.core import cgutils, ir_utils, types
from numba.core.extending import intrinsic


@intrinsic
def _borrowed(typingctx: Any, array: Any) -> Any:
    if not isinstance(array, types.Array):
        return None

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        source = context.make_array(array)(context, builder, value=args[0])
        view = context.make_array(array)(context, builder)
        view.meminfo = cgutils.get_null_value(view.meminfo.type)
        view.parent = cgutils.get_null_value(view.parent.type)
        view.nitems = source.nitems
        view.itemsize = source.itemsize
        view.data = source.data
        view.shape = source.shape
        view.strides = source.strides
        return view._getvalue()

    return array(array), codegen


if TYPE_CHECKING:

    def borrowed(array: np.ndarray) -> np.ndarray:
        """``array`` without its memory record (module docstring): numba counts no references for it or its views."""

else:
    borrowed = _borrowed


def _alias_of_argument(lhs: str, args: Any, alias_map: Any, arg_aliases: Any) -> None:
    # numba's dead-code elimination drops writes into arrays it believes the function made itself: tell it that a
    # borrowed array is its argument (without this, ``borrowed(a.q)[s, b] = v`` was silently removed)
    ir_utils._add_alias(lhs, args[0].name, alias_map, arg_aliases)


ir_utils.alias_func_extensions[("_borrowed", __name__)] = _alias_of_argument
