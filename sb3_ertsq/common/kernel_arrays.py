"""How every algorithm hands its arrays to its compiled step: one StructRef of named arrays, bound once per ``learn()``.

The convention, the same for all five algorithms::

    status = step_kernel(a, *hyperparameters)

- ``a`` is the algorithm's StructRef (one class per algorithm, made by :func:`define_kernel_arrays`) whose fields are
  :data:`STEP_FIELDS`, the step's buffers that every algorithm shares, followed by the algorithm's model arrays,
  named as its ``learner_state`` buffers (``table_transitions``, ``tree_node_int``, ``recorded_states_rows``, ...);
- the hyperparameters follow as scalars (β, γ, ε, N or T, ...);
- the kernel returns 0, or a fault code of :mod:`sb3_ertsq.common.faults` when the step was refused.

One StructRef argument instead of the ~12-30 arrays: numba unboxes each array argument on every call (~70-110 ns
apiece). :func:`bind_kernel` then enters the compiled code through the entry point of the exact signature, which
skips numba's per-call type dispatch (another ~450 ns for a StructRef argument): the whole call costs ~90 ns.
This is also where the own-process planner cuts: the fields are the arrays the two sides share.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from typing import Any

import numba as nb
import numpy as np
from numba.core import types
from numba.experimental import structref

from sb3_ertsq.common.component import ModelComponent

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


def define_kernel_arrays(proxy: type[structref.StructRefProxy], typeclass: type, model_fields: tuple[str, ...]) -> None:
    """Make ``proxy`` the StructRef of :data:`STEP_FIELDS` followed by ``model_fields`` (``proxy.fields`` lists them).

    ``typeclass`` is the algorithm's ``@structref.register``-ed subclass of :class:`KernelArraysType`.
    """
    fields = STEP_FIELDS + tuple(model_fields)
    if len(set(fields)) != len(fields):
        raise ValueError(f"duplicate kernel array fields in {fields}")
    structref.define_proxy(proxy, typeclass, list(fields))
    proxy.fields = fields  # type: ignore[attr-defined]


def make_kernel_arrays(proxy: type[structref.StructRefProxy], arrays: Mapping[str, np.ndarray]) -> Any:
    """An instance of ``proxy`` over ``arrays`` (a mapping holding every field by name; no copies)."""
    fields: tuple[str, ...] = proxy.fields  # type: ignore[attr-defined]
    missing = [name for name in fields if name not in arrays]
    if missing:
        raise KeyError(f"{proxy.__name__} needs the arrays {missing}")
    return proxy(*(arrays[name] for name in fields))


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


def component_fields(prefix: str, component: type[ModelComponent]) -> tuple[str, ...]:
    """The kernel fields of a model component's arrays: its buffers' names ``<prefix>_<array name>``."""
    return tuple(f"{prefix}_{name}" for name in component.ARRAY_NAMES)
