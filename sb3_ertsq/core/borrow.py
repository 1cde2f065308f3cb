"""Borrowed arrays and structs: views that numba does not reference-count, for the compiled hot loops.

Numba counts the references of every array and StructRef a compiled function holds, with an atomic increment and
decrement of its memory record (``NRT_incref`` / ``NRT_decref``) around each view taken, each field read, each
variable an inlined function binds and each argument a called function receives. Its pruning pass removes the pairs
only where no other decrement lies between them; in a loop whose body takes views (a copy's state, its generator)
and calls kernels, few are removed. In ``learn_chunk`` that was about a third of QLearning's time per step: ~17
atomic operations for the env step alone; in ERTS-Q's planning update ~20, half of its time (both measured by
counting them under gdb).

``borrowed(array)`` returns the same array (data, shape, strides) without its memory record; numba skips counting for
such an array (a null check), and every view of it is borrowed too. ``borrowed(struct)`` returns the StructRef as a
*borrowed struct*: the same fields at the same address, typed by a subclass of the struct's type (so overloads that
dispatch on the type still match) whose value holds no memory record. Numba counts nothing for it, and reading a
field gives the field borrowed: an array without its memory record, a component's StructRef as a borrowed struct,
a scalar as it is. Writing a field is refused (a borrowed value stored would outlive what it borrows).

Both are safe only while the original stays alive and unmoved: use them on what a function's arguments hold, inside
that function (and the functions it calls), and never store or return the result. A step kernel borrows its struct
on entry (``a = borrowed(a)``, docs/architecture.md): everything it calls then runs without counting.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, TypeVar

from numba.core import cgutils, imputils, ir_utils, types
from numba.core.datamodel import models
from numba.core.errors import NumbaTypeError
from numba.core.extending import infer_getattr, intrinsic, lower_getattr_generic, lower_setattr_generic, register_model
from numba.core.typing.templates import AttributeTemplate

T = TypeVar("T")


class BorrowedStruct:
    """Mixin of the borrowed struct types: a StructRef type's subclass made by :func:`borrowed_struct_type`."""

    original: types.StructRef

    def __reduce__(self) -> Any:
        # the class is made at run time: rebuild it from the original type (numba's cache index pickles types)
        return borrowed_struct_type, (self.original,)


_BORROWED_CLASSES: dict[type, type] = {}


class _BorrowedStructModel(models.StructModel):
    # the StructRef's one member, its memory record's address, as a plain pointer: nothing for numba to count
    def __init__(self, dmm: Any, fe_type: Any) -> None:
        super().__init__(dmm, fe_type, [("meminfo", types.voidptr)])


def declare_borrowable(struct_class: type) -> None:
    """Make StructRefs of the type class ``struct_class`` borrowable: define their borrowed struct type, its data model
    and its field reads. ``sb3_ertsq.core.structs.define_struct`` calls it for every StructRef class of the package:
    the definitions must exist before numba compiles anything that borrows one (a typing template added in the
    middle of a compilation is not seen by it)."""
    if struct_class in _BORROWED_CLASSES:
        return
    borrowed_class = type(f"Borrowed{struct_class.__name__}", (BorrowedStruct, struct_class), {})
    register_model(borrowed_class)(_BorrowedStructModel)
    _define_field_reads(borrowed_class)
    _BORROWED_CLASSES[struct_class] = borrowed_class


def borrowed_struct_type(struct_type: types.StructRef) -> types.StructRef:
    """The borrowed struct type of ``struct_type`` (itself when it is one)."""
    if isinstance(struct_type, BorrowedStruct):
        return struct_type
    borrowed_class = _BORROWED_CLASSES.get(type(struct_type))
    if borrowed_class is None:
        raise NumbaTypeError(
            f"{type(struct_type).__name__} is not borrowable: define its StructRef with sb3_ertsq.core.structs.define_struct"
        )
    borrowed_type = borrowed_class(struct_type._fields)
    borrowed_type.original = struct_type
    return borrowed_type


def _borrowed_field_type(field_type: Any) -> Any:
    return borrowed_struct_type(field_type) if isinstance(field_type, types.StructRef) else field_type


def _borrowed_array_value(context: Any, builder: Any, array_type: Any, value: Any) -> Any:
    source = context.make_array(array_type)(context, builder, value=value)
    view = context.make_array(array_type)(context, builder)
    view.meminfo = cgutils.get_null_value(view.meminfo.type)
    view.parent = cgutils.get_null_value(view.parent.type)
    view.nitems = source.nitems
    view.itemsize = source.itemsize
    view.data = source.data
    view.shape = source.shape
    view.strides = source.strides
    return view._getvalue()


def _borrowed_struct_value(context: Any, builder: Any, struct_type: Any, value: Any) -> Any:
    if isinstance(struct_type, BorrowedStruct):
        return value
    source = cgutils.create_struct_proxy(struct_type)(context, builder, value=value)
    view = cgutils.create_struct_proxy(borrowed_struct_type(struct_type))(context, builder)
    view.meminfo = builder.bitcast(source.meminfo, view.meminfo.type)
    return view._getvalue()


def _define_field_reads(borrowed_class: type) -> None:
    @infer_getattr
    class BorrowedFieldTypes(AttributeTemplate):
        key = borrowed_class

        def generic_resolve(self, typ: Any, attr: Any) -> Any:  # type: ignore[override]  # (numba: NotImplemented)
            if attr in typ.field_dict:
                return _borrowed_field_type(typ.field_dict[attr])
            return None

    @lower_getattr_generic(borrowed_class)
    def read_field(context: Any, builder: Any, typ: Any, value: Any, attr: str) -> Any:
        data_pointer = context.nrt.meminfo_data(
            builder, cgutils.create_struct_proxy(typ)(context, builder, value=value).meminfo
        )
        payload_type = typ.original.get_data_type()
        alloc_type = context.data_model_manager[payload_type].get_value_type()
        payload = cgutils.create_struct_proxy(payload_type)(
            context, builder, ref=builder.bitcast(data_pointer, alloc_type.as_pointer())
        )
        field_type, field = typ.field_dict[attr], getattr(payload, attr)
        if isinstance(field_type, types.Array):
            return _borrowed_array_value(context, builder, field_type, field)
        if isinstance(field_type, types.StructRef):
            return _borrowed_struct_value(context, builder, field_type, field)
        # scalars and records count nothing; any other value is returned counted, as the StructRef would
        return imputils.impl_ret_borrowed(context, builder, field_type, field)

    @lower_setattr_generic(borrowed_class)
    def refuse_field_write(context: Any, builder: Any, signature: Any, args: Any, attr: str) -> None:
        raise NumbaTypeError(
            f"the field {attr!r} of a borrowed struct is read-only (sb3_ertsq.core.borrow): write it through the StructRef"
        )


@intrinsic
def _borrowed(typingctx: Any, value: Any) -> Any:
    result_type: Any
    if isinstance(value, types.Array):
        result_type = value

        def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
            return _borrowed_array_value(context, builder, value, args[0])

    elif isinstance(value, types.StructRef):
        result_type = borrowed_struct_type(value)

        def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
            return _borrowed_struct_value(context, builder, value, args[0])

    else:
        return None
    return result_type(value), codegen


if TYPE_CHECKING:

    def borrowed(value: T) -> T:
        """``value`` (an array or a StructRef) without its memory record (module docstring): numba counts no
        references for it, its views or its fields."""

else:
    borrowed = _borrowed


def _alias_of_argument(lhs: str, args: Any, alias_map: Any, arg_aliases: Any) -> None:
    # numba's dead-code elimination drops writes into arrays it believes the function made itself: tell it that a
    # borrowed array is its argument (without this, ``borrowed(a.q)[s, b] = v`` was silently removed)
    ir_utils._add_alias(lhs, args[0].name, alias_map, arg_aliases)


ir_utils.alias_func_extensions[("_borrowed", __name__)] = _alias_of_argument
