"""A model's kernel arrays as its step kernel sees them, for tests that call planning kernels directly."""

from __future__ import annotations

from typing import Any

import numpy as np

from sb3_ertsq.core.structs import make_kernel_arrays


def kernel_arrays_of(model: Any) -> tuple[dict[str, np.ndarray], Any]:
    """(the arrays by field name, the StructRef over them) of ``model``'s step, with one env copy's step buffers
    zeroed: planning kernels read and write the model's own learned arrays through it."""
    d = model.grid.n_dims
    step = {
        "state": np.zeros((1, d)),
        "cell": np.zeros(1, dtype=np.int64),
        "actions": np.zeros(1, dtype=np.int64),
        "next_state": np.zeros((1, d)),
        "next_cell": np.zeros(1, dtype=np.int64),
        "reset_state": np.zeros((1, d)),
        "reset_cell": np.zeros(1, dtype=np.int64),
        "rewards": np.zeros(1),
        "terminated": np.zeros(1, dtype=np.bool_),
    }
    arrays = {
        **model.learner_state.views(),
        "q": model.policy.q_table,
        "rng": model.learner_state.view("rng_state"),
        **step,
        **model._transient_kernel_arrays(),
    }
    return arrays, make_kernel_arrays(model.kernel_arrays, arrays)
