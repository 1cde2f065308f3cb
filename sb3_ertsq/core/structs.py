"""The argument of every compiled step: one numba StructRef of named fields, bound once per ``learn()``.

The convention, the same for every algorithm and for both sides of the planner process::

    status = step(a)

- ``a`` is a StructRef (one class per algorithm, made by :func:`define_struct`) whose fields are arrays, the model
  components' own StructRefs (``a.tree``, ``a.recorded_states``, ...), the representation's (``a.representation``)
  and the hyperparameters' record (``a.hyperparameters``, :mod:`sb3_ertsq.core.records`);
- the kernel returns 0, or a status code (:mod:`sb3_ertsq.core.faults`) when it refused the step.

One StructRef argument instead of ~12-30 arrays and scalars: numba unboxes each argument on every call (~70-110 ns
an array). :func:`bind_kernel` then enters the compiled code through the entry point of the exact signature, which
skips numba's per-call type dispatch (another ~450 ns for a StructRef argument): the whole call costs ~90 ns. A
StructRef passed on inside compiled code is one reference to count instead of one per array it holds.

:func:`make_struct` builds the StructRef in a cached kernel rather than through ``proxy(*values)``: numba compiles
the latter's constructor afresh in every process (never cached), about half of a warm first ``learn()``. Each
StructRef class gets a constructor of its own, so that each has its own cache index: loading an index unpickles
every type it names, which imports their modules (one shared index would make a planner process import every
algorithm, Stable-Baselines3 and torch with them).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from typing import Any

import numba as nb
from numba.core import types
from numba.core.extending import overload
from numba.experimental import structref

from sb3_ertsq.core.borrow import declare_borrowable


class StructType(types.StructRef):
    """Base of the package's StructRef types: fields typed by their values (literal types dropped)."""

    def preprocess_fields(self, fields: Any) -> tuple[Any, ...]:
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


def define_struct(proxy: type[structref.StructRefProxy], typeclass: type, fields: tuple[str, ...]) -> None:
    """Make ``proxy`` the StructRef of ``fields`` (``proxy.fields`` lists them) for :func:`make_struct`.

    ``typeclass`` is the ``@structref.register``-ed subclass of :class:`StructType` of ``proxy``.
    """
    if len(set(fields)) != len(fields):
        raise ValueError(f"duplicate fields in {fields}")
    structref.define_proxy(proxy, typeclass, list(fields))
    declare_borrowable(typeclass)
    proxy.fields = fields  # type: ignore[attr-defined]
    proxy.typeclass = typeclass  # type: ignore[attr-defined]
    proxy.constructor = _constructor(proxy)  # type: ignore[attr-defined]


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


def _constructor(proxy: type[structref.StructRefProxy]) -> Any:
    """A cached kernel that makes a new StructRef of ``proxy``'s type from its field values (boxed as ``proxy``)."""

    def new(struct_type: Any, values: tuple[Any, ...]) -> Any:
        struct: Any = structref.new(struct_type)  # type: ignore[call-arg]
        _set_fields(struct, values)
        return struct

    # the name keys numba's cache index: one index per StructRef class (module docstring)
    new.__name__ = new.__qualname__ = f"new_{proxy.__name__}"
    return nb.njit(cache=True)(new)


def make_struct(proxy: type[structref.StructRefProxy], values: Mapping[str, Any]) -> Any:
    """An instance of ``proxy`` over ``values`` (a mapping holding every field by name; arrays are not copied)."""
    fields: tuple[str, ...] = proxy.fields  # type: ignore[attr-defined]
    missing = [name for name in fields if name not in values]
    if missing:
        raise KeyError(f"{proxy.__name__} needs the fields {missing}")
    ordered = tuple(values[name] for name in fields)
    struct_type = proxy.typeclass([(name, nb.typeof(value)) for name, value in zip(fields, ordered, strict=True)])  # type: ignore[attr-defined]
    return proxy.constructor(struct_type, ordered)  # type: ignore[attr-defined]


def bind_kernel(kernel: Any, *args: Any) -> Callable[[], int]:
    """``kernel(*args)`` as a zero-argument callable that enters the compiled code of exactly these argument types."""
    signature = tuple(nb.typeof(arg) for arg in args)
    # Dispatcher.compile returns the entry point of that signature (compiling it, or loading it from the cache)
    entry_point = kernel.compile(signature)
    return functools.partial(entry_point, *args)
