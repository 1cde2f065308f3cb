"""The compiled halves of a learning step when the TreeModel replay component runs in its own process.

The inline step (:func:`sb3_ertsq.planning.tree_planning.tree_planning_step`) is cut along its StructRef's fields:

- the learner keeps Algorithm 2, steps 1-3, 5 and 6 (act ε-greedily, step the env, eq. 3 on the real transition,
  ΔQ of the real update) and hands each real transition to the planner through a ring (:func:`learner_step`);
- the planner process holds the tree model, I_R and planning: steps 4, 7 and 8 — I_R and Update-TreeModel for each
  handed-over transition, then T planning updates per transition (:func:`planner_work`).

Both sides map the same Q-table, ΔQ and record of hyperparameters (and, in ``"lockstep"``, the same PRNG state and
statistics), and each calls its kernel as every step is called: ``status = kernel(a)``. The channel between them is
the ring and a few cumulative int64 counters, each alone on a 64-byte cache line:

- ``INSERTED`` (written by the learner only): transitions handed over since the planner started;
- ``CONSUMED`` (planner only): transitions learnt into I_R and the tree;
- ``PLANNED`` (planner only): planning updates made.

The rate limiter, in the manner of Reverb's ``SampleToInsertRatio``: the learner may hand over a step of n
transitions only while ``T * (INSERTED + n) - PLANNED <= T * window`` (and the ring has room), and the planner plans
only while ``PLANNED < T * CONSUMED``. So at every moment ``0 <= T * INSERTED - PLANNED <= T * window``: the planner
never plans ahead of the real data and never falls more than ``window`` real steps behind, and after the final drain
of ``learn()`` exactly T planning updates per real step were made. docs/planner.md gives the consistency model.
"""

from __future__ import annotations

from typing import Any

import numba as nb
from numba.experimental import structref

from sb3_ertsq.common.kernels import define_step_struct, next_actions, real_updates_tracking, step_fault
from sb3_ertsq.core.borrow import borrowed
from sb3_ertsq.core.faults import NON_FINITE_PLANNING_UPDATE, OK
from sb3_ertsq.core.structs import StructType, define_struct
from sb3_ertsq.planning.tree_planning import DELTA_Q_ACCUMULATED, TRANSIENT_FIELDS, learn_transition, planning_update

# Counter slots (int64), one per cache line of the ``counters`` array.
COUNTER_STRIDE = 8
INSERTED = 0 * COUNTER_STRIDE  # learner
CONSUMED = 1 * COUNTER_STRIDE  # planner
PLANNED = 2 * COUNTER_STRIDE  # planner
PAUSE_REQUEST = 3 * COUNTER_STRIDE  # learner: 1 asks the planner to stop touching the model
PAUSE_ACK = 4 * COUNTER_STRIDE  # planner: 1 while it is paused
PLANNER_FAULT = 5 * COUNTER_STRIDE  # planner: a fault code of sb3_ertsq.core.faults, 0 while none
BLOCKED_AT = 6 * COUNTER_STRIDE  # learner: CONSUMED + PLANNED as the rate limiter saw them when it held a step back
N_COUNTERS = 7 * COUNTER_STRIDE

# Statuses of learner_step besides OK and the fault codes (negative, so that the hot loop's `if status:` sees them).
BLOCKED = -1  # the planner is `window` steps behind or the ring is full: nothing was done, call again later
HANDED_OVER = -2  # lockstep: the transitions are with the planner; wait for it, then call learner_act

RING_FIELDS = ("ring_state", "ring_actions", "ring_next_state", "ring_rewards", "ring_terminated")
# What one planner_work call may do before the planner's loop looks at its messages and the pause flag (~10-50 µs).
MAX_UPDATES_PER_CALL = 256


@structref.register
class ProcessLearnerArraysType(StructType):
    pass


class ProcessLearnerArrays(structref.StructRefProxy):
    """The learner's side: the step's fields (``STEP_FIELDS``, the record included), ΔQ, the ring and the counters."""


define_step_struct(ProcessLearnerArrays, ProcessLearnerArraysType, ("delta_q", *RING_FIELDS, "counters"))


@structref.register
class ProcessPlannerArraysType(StructType):
    pass


class ProcessPlannerArrays(structref.StructRefProxy):
    """The planner's side: Q, its PRNG state and statistics, the record, ΔQ, the tree, I_R, the derived fields of
    :class:`~sb3_ertsq.planning.tree_planning.TreePlanningArrays`, the ring and the counters."""


PLANNER_FIELDS = (
    "q",
    "q_representation",
    "rng",
    "stats",
    "hyperparameters",
    "delta_q",
    "cell_plan_counts",
    "tree",
    "recorded_states",
    *TRANSIENT_FIELDS,
    *RING_FIELDS,
    "counters",
)
define_struct(ProcessPlannerArrays, ProcessPlannerArraysType, PLANNER_FIELDS)


@nb.njit(cache=True, error_model="numpy")
def learner_step(a: Any) -> int:
    """The learner's part of one real step: check, eq. 3 on the real transitions, hand them to the planner.

    Returns a fault code (nothing done), BLOCKED (nothing done: the rate limiter or a full ring), or — having handed
    the transitions over — OK after advancing i_t and choosing the next actions (async), else HANDED_OVER (lockstep).
    """
    a = borrowed(a)  # nothing below counts references (sb3_ertsq.core.borrow)
    h = a.hyperparameters[0]
    fault = step_fault(a, h)
    if fault:
        return fault
    n = a.state.shape[0]
    capacity = a.ring_actions.shape[0]
    inserted, consumed, planned = a.counters[INSERTED], a.counters[CONSUMED], a.counters[PLANNED]
    if inserted + n - consumed > capacity or h.planning_steps * (inserted + n - h.planner_window) > planned:
        # the learner waits for any progress since these values (progress made meanwhile counts too)
        a.counters[BLOCKED_AT] = consumed + planned
        return BLOCKED
    # Algorithm 2, step 6: eq. 3 on the real transition, keeping |δ| as ΔQ for eq. 13
    real_updates_tracking(a, h, h.delta_q == DELTA_Q_ACCUMULATED)
    for k in range(n):
        slot = (inserted + k) % capacity
        # element by element, as kernels.advance says why
        for d in range(a.state.shape[1]):
            a.ring_state[slot, d] = a.state[k, d]
            a.ring_next_state[slot, d] = a.next_state[k, d]
        a.ring_actions[slot] = a.actions[k]
        a.ring_rewards[slot] = a.rewards[k]
        a.ring_terminated[slot] = a.terminated[k]
    # published after the ring entries are written (docs/planner.md: why the planner then sees them)
    a.counters[INSERTED] = inserted + n
    if h.lockstep:
        return HANDED_OVER
    next_actions(a, h)
    return OK


@nb.njit(cache=True, error_model="numpy")
def learner_act(a: Any) -> int:
    """lockstep, once the planner is done with the step: i_t <- the next observation, and ε-greedy actions for it."""
    a = borrowed(a)  # nothing below counts references (sb3_ertsq.core.borrow)
    next_actions(a, a.hyperparameters[0])
    return OK


@nb.njit(cache=True, error_model="numpy")
def planner_work(a: Any) -> int:
    """The planner's part: steps 4 and 7 for every transition handed over, then up to ``MAX_UPDATES_PER_CALL`` of the
    planning updates owed (T per consumed transition). Returns OK, or NON_FINITE_PLANNING_UPDATE (not applied)."""
    a = borrowed(a)  # nothing below counts references (sb3_ertsq.core.borrow)
    h = a.hyperparameters[0]
    capacity = a.ring_actions.shape[0]
    consumed = a.counters[CONSUMED]
    inserted = a.counters[INSERTED]
    while consumed < inserted:
        slot = consumed % capacity
        learn_transition(
            a, a.ring_state[slot], a.ring_actions[slot], a.ring_next_state[slot], a.ring_rewards[slot], a.ring_terminated[slot]
        )
        consumed += 1
        # published after the slot is read: the learner may then overwrite it
        a.counters[CONSUMED] = consumed
    planned = a.counters[PLANNED]
    owed = h.planning_steps * consumed
    done = 0
    while planned < owed and done < MAX_UPDATES_PER_CALL:
        if not planning_update(a, h):
            a.counters[PLANNER_FAULT] = NON_FINITE_PLANNING_UPDATE
            return NON_FINITE_PLANNING_UPDATE
        planned += 1
        done += 1
        a.counters[PLANNED] = planned
    return OK
