"""A model's step StructRef as its step kernel sees it, for tests that call planning kernels directly."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np

from sb3_ertsq.core.records import new_record
from sb3_ertsq.core.structs import make_struct


def step_struct_of(model: Any) -> tuple[dict[str, Any], Any, np.ndarray]:
    """(the values by field name, the StructRef over them, its hyperparameters' record) of ``model``'s step, with one
    env copy's step buffers zeroed: planning kernels read and write the model's own learned arrays through it, and
    read their hyperparameters from the record (``record[0]``, which a test may change field by field)."""
    d = model.grid.n_dims
    source = SimpleNamespace(
        next_state=np.zeros((1, d)),
        next_cell=np.zeros(1, dtype=np.int64),
        reset_state=np.zeros((1, d)),
        reset_cell=np.zeros(1, dtype=np.int64),
        rewards=np.zeros(1),
        terminated=np.zeros(1, dtype=np.bool_),
        dones=np.zeros(1, dtype=np.bool_),
        n_envs=1,
    )
    model._record = new_record(model.hyperparameter_record)
    model._refresh_record()
    values = model._step_values(source, np.zeros((1, d)), np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int64))
    return values, make_struct(model.step_struct, values), model._record
