"""Mending the tree model and I_R after the planner process died in the middle of changing them.

A planner killed by SIGKILL (or the out-of-memory killer) can stop half-way through a tree split or an I_R insert.
The learner owns the shared arrays and outlives it, so it checks both components' invariants and rebuilds a broken
one from what it stores: the tree by inserting its stored samples again, oldest first, into a fresh tree (the
splits then follow from the samples; the planning counts C of eq. 13 start again from zero); I_R by recording its
stored states again. Q and ΔQ need no mending: every update of them is a single aligned 8-byte store.
"""

from __future__ import annotations

from typing import Any

import numba as nb
import numpy as np

from sb3_ertsq.core.rng import seed_state
from sb3_ertsq.models.state_memory import SIZE, StateMemory
from sb3_ertsq.models.tree.layout import DELTA_SCALE, RING_POS, RING_SIZE, s_delta_col, s_reward_col, s_terminal_col
from sb3_ertsq.models.tree.model import TreeModel
from sb3_ertsq.models.tree.split import tree_insert


@nb.njit(cache=True, error_model="numpy")
def _replay_samples(old: Any, fresh: Any) -> int:
    """Insert the ``old`` tree's stored samples, oldest first, into the ``fresh`` one (both :class:`TreeArrays`);
    returns how many were replayed."""
    old_sample_int, old_sample_float, old_meta, old_params = old.sample_int, old.sample_float, old.meta, old.params
    memory = old_sample_int.shape[0]
    n_dims = (old_sample_float.shape[1] - 2) // 2
    size = min(max(old_meta[RING_SIZE], 0), memory)
    start = min(max(old_meta[RING_POS], 0), memory - 1) if size == memory else 0
    state = np.empty(n_dims)
    next_state = np.empty(n_dims)
    replayed = 0
    for i in range(size):
        slot = (start + i) % memory
        action = old_sample_int[slot, 1]
        row = old_sample_float[slot]
        if not (0 <= action < fresh.leaf_stats.shape[1]) or not np.all(np.isfinite(row)):
            continue  # the slot the planner was writing when it died
        for d in range(n_dims):
            state[d] = row[d]
            next_state[d] = row[d] + row[s_delta_col(n_dims) + d] * old_params[DELTA_SCALE + d]
        tree_insert(fresh, state, action, next_state, row[s_reward_col(n_dims)], row[s_terminal_col(n_dims)] > 0.5)
        replayed += 1
    return replayed


def repair_tree(tree: TreeModel) -> str | None:
    """Rebuild ``tree`` in place if its invariants are broken; what was done, or None when it was sound."""
    try:
        tree.validate()
        return None
    except ValueError as error:
        problem = str(error)
    fresh = TreeModel(**tree.config)
    replayed = _replay_samples(tree.struct(), fresh.struct())
    for name, array in fresh.arrays().items():
        np.copyto(getattr(tree, name), array)
    tree.validate()
    return f"the tree model was inconsistent ({problem}) and was rebuilt from its {replayed} stored samples"


def repair_state_memory(memory: StateMemory) -> str | None:
    """Rebuild I_R in place if its invariants are broken; what was done, or None when it was sound."""
    try:
        memory.validate()
        return None
    except ValueError as error:
        problem = str(error)
    size = int(min(max(memory.meta[SIZE], 0), memory.capacity))
    states = [row.copy() for row in memory.rows[:size] if np.all(np.isfinite(row))]
    fresh = StateMemory(**memory.config)
    rng = seed_state(0)  # below capacity, recording draws nothing
    for state in states:
        fresh.record(state, rng)
    for name, array in fresh.arrays().items():
        np.copyto(getattr(memory, name), array)
    memory.validate()
    return f"I_R was inconsistent ({problem}) and was rebuilt from its {len(states)} stored states"


def prepare_repairs(tree: TreeModel, memory: StateMemory) -> None:
    """Load (or compile) the repair kernels for these components now, before learning starts, so that mending a model
    after a killed planner never waits for a compile (several seconds on a cold cache)."""
    fresh = TreeModel(**tree.config)
    fresh.validate()
    _replay_samples(fresh.struct(), TreeModel(**tree.config).struct())
    empty = StateMemory(**memory.config)
    empty.validate()
    empty.record(memory.rows[0].copy(), seed_state(0))
