"""Prioritized sweeping on the tree model: the paper's future work (section 5), PrioritizedERTSQ's step kernel.

Prioritized sweeping (Moore & Atkeson 1993; Sutton & Barto 2018, section 8.4) plans where values are changing: a
queue orders state-action pairs by the size of the update they would make, |r + γ max Q(s') − Q(s, a)|; each
planning step pops the largest, updates it from the model, and queues the pairs the model says lead into the
state whose value just moved (its *predecessors*), with their own update sizes. What changes here:

- **Continuous states.** Q is over the cells of discrete(·), the model over continuous states. A queued pair is a
  state of I_R (a row) and an action, the unit ERTS-Q plans from (Algorithm 4), keyed ``row * A + action``.
- **A learned tree, not a table.** The tree predicts i + μ for (i, a) but cannot be inverted, so predecessors come
  from experience and are checked with the model: each real transition i_t --a_t--> i_{t+1} files (row of i_t,
  a_t) under the cell discrete(i_{t+1}) (up to ``predecessors_per_cell`` per cell, the newest replacing the
  oldest). When a pair of cell s is updated, each filed predecessor is predicted again by the tree; if the tree
  still says it leads to s, its update size is computed from that prediction and it is queued when above θ.
- **Priorities from the model.** A real step queues its own pair with the |δ| of its real update (the error the
  model can still spread); a popped pair is updated from the tree's prediction (eq. 14-17, as ERTS-Q does).
- **An empty queue** (nothing above θ: early on, or once values settle) falls back to ERTS-Q's planning update with
  eq. 13, so PrioritizedERTSQ never plans less than ERTS-Q.

I_R replaces rows once full (a reservoir); a queued or filed key then names the row's new state, which is
harmless: its priority is recomputed from the model whenever it is used.
"""

from __future__ import annotations

from typing import Any

import numba as nb
from numba.experimental import structref

from sb3_ertsq.common.kernels import define_step_struct, next_actions, q_target, real_updates_tracking, step_fault
from sb3_ertsq.core.borrow import borrowed
from sb3_ertsq.core.faults import NON_FINITE_PLANNING_UPDATE, OK
from sb3_ertsq.core.records import record_dtype
from sb3_ertsq.core.structs import StructType
from sb3_ertsq.models.state_memory import SIZE as STORED_STATES
from sb3_ertsq.planning.tree_planning import (
    DELTA_Q_ACCUMULATED,
    TRANSIENT_FIELDS,
    TREE_PLANNING_FIELDS,
    learn_transition,
    planning_update,
    recorded_state_leaf,
    simulated_next_cell,
    simulated_update,
)
from sb3_ertsq.prioritized_erts_q.priority_queue import SIZE, heap_pop, heap_push
from sb3_ertsq.representation.base import q_value, row_of

# The record of PrioritizedERTSQ: the tree methods' (sb3_ertsq.planning.tree_planning), and θ.
HYPERPARAMETERS = record_dtype({**TREE_PLANNING_FIELDS, "priority_threshold": float})
# The predecessors' arrays (learner state, saved with the model); the queue is ``queue`` (its own StructRef).
SWEEP_FIELDS = ("queue", "predecessors", "predecessor_count", "sweep_stats")
# sweep_stats: pops (planning updates drawn from the queue), pushes (insertions or raised priorities)
SWEEP_POPS = 0
SWEEP_PUSHES = 1
N_SWEEP_STATS = 2


@structref.register
class PrioritizedPlanningArraysType(StructType):
    pass


class PrioritizedPlanningArrays(structref.StructRefProxy):
    """:class:`~sb3_ertsq.planning.tree_planning.TreePlanningArrays` plus the priority queue and the predecessors."""


define_step_struct(
    PrioritizedPlanningArrays,
    PrioritizedPlanningArraysType,
    ("tree", "recorded_states", "delta_q", "cell_plan_counts", *SWEEP_FIELDS, *TRANSIENT_FIELDS),
)


@nb.njit(cache=True, error_model="numpy")
def queue_pair(a: Any, key: int, priority: float) -> None:
    heap_push(a.queue, key, priority)
    a.sweep_stats[SWEEP_PUSHES] += 1


@nb.njit(cache=True, error_model="numpy")
def file_predecessor(a: Any, cell: int, key: int) -> None:
    """(row, action) ``key`` led into ``cell``: keep it among the cell's newest ``predecessors.shape[1]``."""
    predecessors, counts = a.predecessors, a.predecessor_count
    slots = predecessors.shape[1]
    filled = min(counts[cell], slots)
    for j in range(filled):
        if predecessors[cell, j] == key:
            return
    predecessors[cell, counts[cell] % slots] = key
    counts[cell] += 1


@nb.njit(cache=True, error_model="numpy")
def queue_predecessors(a: Any, h: Any, s: int) -> None:
    """Queue the filed predecessors of cell ``s`` that the tree still predicts to lead into s, by the size of the
    update the prediction would make now (when above θ)."""
    q, rows, next_point, predecessors = a.q, a.recorded_states.rows, a.next_point, a.predecessors
    n_actions = q.shape[1]
    n_rows = a.recorded_states.meta[STORED_STATES]
    filled = min(a.predecessor_count[s], predecessors.shape[1])
    for j in range(filled):
        key = predecessors[s, j]
        row, action = key // n_actions, key % n_actions
        if row >= n_rows:
            continue
        leaf = recorded_state_leaf(a, row)
        known, reward, terminal, s_next = simulated_next_cell(a, row, leaf, action)
        if not known or s_next != s:
            continue
        point = rows[row]
        s_row = row_of(a.representation, point)
        target = q_target(a.q_representation, q, reward, s_next, next_point, terminal, h.gamma)
        priority = abs(target - q_value(a.q_representation, q, s_row, point, action))
        if priority > h.priority_threshold:
            queue_pair(a, key, priority)


@nb.njit(cache=True, error_model="numpy")
def sweep_update(a: Any, h: Any) -> bool:
    """One planning update from the queue: pop the largest pair, update it from the tree's prediction (Algorithm 4,
    steps 4-6), queue its cell's predecessors. False when the update would make Q non-finite (not applied)."""
    key, _ = heap_pop(a.queue)
    n_actions = a.q.shape[1]
    row, action = key // n_actions, key % n_actions
    leaf = recorded_state_leaf(a, row)
    s = row_of(a.representation, a.recorded_states.rows[row])
    a.sweep_stats[SWEEP_POPS] += 1
    if not simulated_update(a, h, row, leaf, s, action):
        return False
    queue_predecessors(a, h, s)
    return True


@nb.njit(cache=True, error_model="numpy")
def prioritized_step(a: Any) -> int:
    """One real step of PrioritizedERTSQ over a :class:`PrioritizedPlanningArrays`; a fault code or 0."""
    a = borrowed(a)  # nothing below counts references (sb3_ertsq.core.borrow)
    h = a.hyperparameters[0]
    fault = step_fault(a, h)
    if fault:
        return fault
    # Algorithm 2, step 6: eq. 3 on the real transitions; |δ| of each is kept in delta_q (its priority; with
    # delta_q="accumulated", the error the pair gathered since it was last planned)
    real_updates_tracking(a, h, h.delta_q == DELTA_Q_ACCUMULATED)
    n_actions = a.q.shape[1]
    for k in range(a.state.shape[0]):
        # steps 4 and 7, then the pair is filed as a predecessor of the cell it led into, and queued
        row = learn_transition(a, a.state[k], a.actions[k], a.next_state[k], a.rewards[k], a.terminated[k])
        if row < 0:
            continue
        key = row * n_actions + a.actions[k]
        file_predecessor(a, a.next_cell[k], key)
        priority = a.delta_q[a.cell[k], a.actions[k]]
        if priority > h.priority_threshold:
            queue_pair(a, key, priority)
    # step 8: T planning updates per real step, from the queue while it holds pairs, else eq. 13
    for _ in range(h.planning_steps * a.state.shape[0]):
        if a.queue.meta[SIZE] > 0:
            ok = sweep_update(a, h)
        else:
            ok = planning_update(a, h)
        if not ok:
            return NON_FINITE_PLANNING_UPDATE
    next_actions(a, h)
    return OK
