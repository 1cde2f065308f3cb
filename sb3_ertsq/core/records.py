"""An algorithm's hyperparameters as one compiled record: a numpy structured array of one element.

Each algorithm names the fields its compiled step reads (:func:`record_dtype`), in one place; ``learn()`` fills the
record from the model's current values (scheduled β and ε included) and hands it to the step inside its StructRef
(:mod:`sb3_ertsq.core.structs`), where the kernels read ``h = a.hyperparameters[0]`` and then ``h.learning_rate``,
``h.gamma``, ... A schedule refresh writes the new values into the same record: nothing is bound again. The planner
process maps the tree methods' record from shared memory, so a value reaches both processes the same way.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

# The field types a record may hold (numba reads each as its scalar type).
FIELD_TYPES = {int: np.int64, float: np.float64, bool: np.bool_}


def record_dtype(fields: Mapping[str, type]) -> np.dtype:
    """The record of ``fields`` (name -> ``int``, ``float`` or ``bool``), laid out as a C struct would be."""
    unknown = {name: kind for name, kind in fields.items() if kind not in FIELD_TYPES}
    if unknown:
        raise TypeError(f"record fields must be int, float or bool, got {unknown}")
    return np.dtype([(name, FIELD_TYPES[kind]) for name, kind in fields.items()], align=True)


def new_record(dtype: np.dtype) -> np.ndarray:
    """A record of ``dtype``, zero-filled: the one-element array the kernels read."""
    return np.zeros(1, dtype=dtype)


def fill_record(record: np.ndarray, values: Mapping[str, Any]) -> None:
    """Write ``values`` into ``record``: exactly its fields, each by name (a name it lacks, or one left out, is a bug)."""
    names = record.dtype.names or ()
    if set(values) != set(names):
        raise KeyError(f"the record's fields are {list(names)}; got values for {sorted(values)}")
    for name, value in values.items():
        record[name][0] = value
