"""The one shape of every learned model component: the experience table, the Dyna model, the tree model and I_R.

A component's whole state is a few preallocated numpy arrays, so that compiled kernels update it in place, SB3's
save/load restores it bit-exactly as torch buffers, and another process can work on it through shared memory.
Each component:

- lists its arrays in ``ARRAY_NAMES``, each an attribute of the same name and a field of its StructRef
  (``struct_class``), which is how compiled code takes the component: whole, never as loose arrays;
- allocates fresh arrays from its constructor arguments, which :attr:`config` gives back, and says beforehand how
  many bytes they take (:meth:`array_bytes`, so that a too large model is refused before it is allocated);
- returns its live arrays by name from :meth:`arrays`, and a StructRef over them from :meth:`struct`;
- is rebuilt over given arrays by :meth:`from_arrays`, which checks names, shapes and dtypes and then the
  component's own invariants (:meth:`validate`, a ``ValueError`` naming what is broken).

The algorithms keep each component's arrays as buffers named ``<prefix>_<array name>`` and hold one unvalidated
view over them (``from_arrays(..., copy=False, validate=False)``), validated once when a model file is loaded.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import Any, ClassVar, TypeVar

import numpy as np
from numba.experimental import structref

from sb3_ertsq.core.structs import make_struct

SelfComponent = TypeVar("SelfComponent", bound="ModelComponent")


class ModelComponent(ABC):
    """Base of the model components: arrays by name, their configuration, and rebuilding from saved arrays."""

    ARRAY_NAMES: ClassVar[tuple[str, ...]]
    # the StructRef compiled code takes the component as (its fields: ARRAY_NAMES; sb3_ertsq.core.structs)
    struct_class: ClassVar[type[structref.StructRefProxy]]
    # the name used in error messages ("the tree model", "I_R", ...)
    description: ClassVar[str]

    @property
    @abstractmethod
    def config(self) -> dict[str, Any]:
        """The constructor arguments: ``type(c).from_arrays(c.arrays(), **c.config)`` rebuilds the component."""

    @classmethod
    @abstractmethod
    def array_bytes(cls, **config: Any) -> int:
        """The bytes the arrays of a component of this configuration take, computed without allocating them."""

    @abstractmethod
    def validate(self) -> None:
        """Raise ``ValueError`` naming the first broken invariant of the arrays' content."""

    def arrays(self) -> dict[str, np.ndarray]:
        """The component's whole state: its live arrays (not copies), in ``ARRAY_NAMES`` order."""
        return {name: getattr(self, name) for name in self.ARRAY_NAMES}

    def struct(self) -> Any:
        """The component as compiled code takes it: a StructRef over its live arrays (made once per set of arrays)."""
        arrays = self.arrays()
        # the StructRef holds the arrays, so while it is cached their ids name them
        key = tuple(id(array) for array in arrays.values())
        if getattr(self, "_struct_key", None) != key:
            self._struct = make_struct(self.struct_class, arrays)
            self._struct_key = key
        return self._struct

    @classmethod
    def from_arrays(
        cls: type[SelfComponent],
        arrays: Mapping[str, np.ndarray],
        *,
        copy: bool = True,
        validate: bool = True,
        **config: Any,
    ) -> SelfComponent:
        """A component over ``arrays`` (copies of them, or the arrays themselves with ``copy=False``).

        Each array must have the name, shape and dtype that ``cls(**config)`` allocates; adopted arrays (e.g. shared
        memory) must also be C-contiguous and writeable. ``validate`` then checks the content's invariants.
        """
        component = cls(**config)
        if not isinstance(arrays, Mapping):
            raise TypeError(f"{cls.description} arrays must be a mapping of name -> numpy array, got {type(arrays).__name__}")
        missing = [name for name in cls.ARRAY_NAMES if name not in arrays]
        unexpected = sorted(set(arrays) - set(cls.ARRAY_NAMES))
        if missing or unexpected:
            raise ValueError(f"{cls.description} arrays: missing {missing}, unexpected {unexpected}")
        for name in cls.ARRAY_NAMES:
            setattr(component, name, adopt(f"{cls.description} arrays: {name}", arrays[name], getattr(component, name), copy))
        if validate:
            component.validate()
        return component


def adopt(what: str, value: Any, template: np.ndarray, copy: bool) -> np.ndarray:
    """``value`` checked against the shape and dtype of ``template``; a C-ordered copy unless ``copy`` is False."""
    if not isinstance(value, np.ndarray):
        raise TypeError(f"{what} must be a numpy array, got {type(value).__name__}")
    if value.dtype != template.dtype:
        raise TypeError(f"{what} has dtype {value.dtype}, expected {template.dtype}")
    if value.shape != template.shape:
        raise ValueError(f"{what} has shape {value.shape}, expected {template.shape}")
    if copy:
        return np.array(value, order="C", copy=True)
    if not (value.flags.c_contiguous and value.flags.writeable):
        raise ValueError(f"{what} must be C-contiguous and writeable to be adopted without a copy")
    return value
