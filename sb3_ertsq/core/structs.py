"""How every algorithm hands its arrays to its compiled step: one StructRef of named arrays, bound once per ``learn()``.

The convention, the same for all five algorithms::

    status = step_kernel(a, *hyperparameters)

- ``a`` is the algorithm's StructRef (one class per algorithm, made by :func:`define_kernel_arrays`) whose fields are
  :data:`STEP_FIELDS`, the step's buffers that every algorithm shares, followed by the algorithm's model arrays,
  named as its ``learner_state`` buffers (``table_transitions``, ``tree_node_int``, ``recorded_states_rows``, ...);
- the hyperparameters follow as scalars (β, γ, ε, N or T, ...);
- the kernel returns 0, or a fault code of :mod:`sb3_ertsq.core.faults` when the step was refused.

One StructRef argument instead of the ~12-30 arrays: numba unboxes each array argument on every call (~70-110 ns
apiece). :func:`bind_kernel` then enters the compiled code through the entry point of the exact signature, which
skips numba's per-call type dispatch (another ~450 ns for a StructRef argument): the whole call costs ~90 ns.
This is also where the own-process planner cuts: the fields are the arrays the two sides share.

:func:`make_kernel_arrays` builds the StructRef in a cached kernel rather than through ``proxy(*arrays)``: numba
compiles the latter's constructor afresh in every process (never cached), about half of a warm first ``learn()``.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from typing import Any

import numba as nb
import numpy as np
from numba.core import types
from numba.core.extending import overload
from numba.experimental import structref

# The buffers of one vectorized step (n env copies, d state dimensions, S cells, A actions):
#   q (S, A) the Q-table; rng (4,) the PRNG state; stats (4,) the TD-error accumulators (sb3_ertsq.common.kernels);
#   state (n, d) / cell (n,): i_t and s_t, advanced by the kernel; actions (n,): a_t, rewritten by the kernel;
#   next_state, next_cell, reset_state, reset_cell, rewards, terminated: the TransitionSource's buffers.
STEP_FIELDS = (
    "q", "rng", "stats", "state", "cell", "actions", "next_state", "next_cell", "reset_state", "reset_cell", "rewards",
    "terminated",
)  # fmt: skip


class KernelArraysType(types.StructRef):
    """Base of the algorithms' StructRef types: fields typed by their values (literal types dropped)."""

    def preprocess_fields(self, fields: Any) -> tuple[Any, ...]:
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


def define_arrays(proxy: type[structref.StructRefProxy], typeclass: type, fields: tuple[str, ...]) -> None:
    """Make ``proxy`` the StructRef of ``fields`` (``proxy.fields`` lists them) for :func:`make_kernel_arrays`.

    ``typeclass`` is the ``@structref.register``-ed subclass of :class:`KernelArraysType` of ``proxy``.
    """
    if len(set(fields)) != len(fields):
        raise ValueError(f"duplicate kernel array fields in {fields}")
    structref.define_proxy(proxy, typeclass, list(fields))
    proxy.fields = fields  # type: ignore[attr-defined]
    proxy.typeclass = typeclass  # type: ignore[attr-defined]


def define_kernel_arrays(proxy: type[structref.StructRefProxy], typeclass: type, model_fields: tuple[str, ...]) -> None:
    """Make ``proxy`` the StructRef of :data:`STEP_FIELDS` followed by ``model_fields`` (``proxy.fields`` lists them).

    ``typeclass`` is the algorithm's ``@structref.register``-ed subclass of :class:`KernelArraysType`.
    """
    define_arrays(proxy, typeclass, STEP_FIELDS + tuple(model_fields))


def _set_fields(struct: Any, values: tuple[Any, ...]) -> None:
    """In compiled code only: store ``values`` into the fields of ``struct``, in the order of its fields."""
    raise NotImplementedError("_set_fields runs in compiled code only")


@overload(_set_fields)
def _set_fields_impl(struct: Any, values: Any) -> Any:
    # one store per field, written out for the struct's field names (as numba's own structref constructor does)
    names = list(struct.field_dict)
    lines = [f"    struct.{name} = values[{i}]" for i, name in enumerate(names)]
    namespace: dict[str, Any] = {}
    exec("def impl(struct, values):\n" + "\n".join(lines or ["    pass"]) + "\n", namespace)
    impl = namespace["impl"]
    # numba wants the implementation's signature to equal this function's, annotations included
    impl.__annotations__ = dict(_set_fields_impl.__annotations__)
    return impl


@nb.njit(cache=True)
def _new_kernel_arrays(struct_type: Any, values: tuple[Any, ...]) -> Any:
    """A new StructRef of type ``struct_type`` holding ``values`` (boxed as its proxy class)."""
    struct: Any = structref.new(struct_type)  # type: ignore[call-arg]
    _set_fields(struct, values)
    return struct


def make_kernel_arrays(proxy: type[structref.StructRefProxy], arrays: Mapping[str, np.ndarray]) -> Any:
    """An instance of ``proxy`` over ``arrays`` (a mapping holding every field by name; no copies)."""
    fields: tuple[str, ...] = proxy.fields  # type: ignore[attr-defined]
    missing = [name for name in fields if name not in arrays]
    if missing:
        raise KeyError(f"{proxy.__name__} needs the arrays {missing}")
    values = tuple(arrays[name] for name in fields)
    struct_type = proxy.typeclass([(name, nb.typeof(value)) for name, value in zip(fields, values, strict=True)])  # type: ignore[attr-defined]
    return _new_kernel_arrays(struct_type, values)


def bind_kernel(kernel: Any, *args: Any) -> Callable[[], int]:
    """``kernel(*args)`` as a zero-argument callable that enters the compiled code of exactly these argument types."""
    signature = tuple(nb.typeof(arg) for arg in args)
    # Dispatcher.compile returns the entry point of that signature (compiling it, or loading it from the cache)
    entry_point = kernel.compile(signature)
    return functools.partial(entry_point, *args)


def rebind_kernel(bound: Callable[[], int], *hyperparameters: Any) -> Callable[[], int]:
    """A kernel bound by :func:`bind_kernel` with new values of its hyperparameters (of the same types): the same
    entry point and StructRef, no signature lookup (a scheduled β or ε is refreshed this way)."""
    assert isinstance(bound, functools.partial)
    return functools.partial(bound.func, bound.args[0], *hyperparameters)
