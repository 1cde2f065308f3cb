"""The compiled planning that ERTS-Q and tree-based Dyna-Q share: learning the tree model and I_R from each real
step, and T planning updates from the tree (Algorithm 4).

Both record each real i_t in I_R (Algorithm 2, step 4) and feed (i_t, a_t, i_{t+1}, r_{t+1}) to the tree model
(step 7); both plan T times per real step from a state drawn from I_R, predicting i_{t+1} = i_t + μ (eq. 17) and
updating Q on discrete(i_t), discrete(i_{t+1}) with eq. 3. They differ only in the planning action of step 3
(:func:`planning_action`): eq. 13 for ERTS-Q, uniformly random for tree-based Dyna-Q, as their records say.

The step inline is :func:`tree_planning_step`; with a planner process the same :func:`learn_transition` and
:func:`planning_update` run there (:mod:`sb3_ertsq.planning.process.kernels`).
"""

from __future__ import annotations

import math
from typing import Any

import numba as nb
import numpy as np
from numba.experimental import structref

from sb3_ertsq.common.kernels import (
    STAT_PLANNING_TD,
    STAT_PLANNING_UPDATES,
    define_step_struct,
    next_actions,
    q_target,
    q_update_toward,
    real_updates_tracking,
    step_fault,
)
from sb3_ertsq.core.borrow import borrowed
from sb3_ertsq.core.faults import NON_FINITE_PLANNING_UPDATE, OK
from sb3_ertsq.core.records import record_dtype
from sb3_ertsq.core.rng import randint
from sb3_ertsq.core.structs import StructType
from sb3_ertsq.models.state_memory import N_SEEN, state_memory_draw, state_memory_record
from sb3_ertsq.models.tree.kernels import count_planning, descend, predict_next
from sb3_ertsq.models.tree.layout import N_NODES, PLAN_COUNT, PLAN_COUNT_A
from sb3_ertsq.models.tree.split import tree_insert
from sb3_ertsq.planning.action_selection import select_action
from sb3_ertsq.representation.base import q_refine, q_value, row_of

# planning_action: the action of Algorithm 4, step 3
RANDOM_ACTION = 0  # tree-based Dyna-Q (ref. [27]): uniformly random
EQ13_ACTION = 1  # ERTS-Q: the action-selection function of eq. 13
# delta_q: what ΔQ(s, a) of eq. 13 is (ERTSQ's readings, docs/paper-notes.md): |δ| of the pair's latest update,
# real or simulated; |δ| of its real updates summed since it was last planned; |δ| the tree's prediction gives now
DELTA_Q_LATEST, DELTA_Q_ACCUMULATED, DELTA_Q_PREDICTED = 0, 1, 2

# The record of the tree methods (sb3_ertsq.core.records): every value their kernels read, inline and in the planner
# process. T, β, γ, ε, λ of Q(λ); the planning action; eq. 13's λ and ν and its reading (relative_delta_q: |ΔQ| over the
# state's largest; counts_per_cell: C counted per cell of discrete(·) instead of per leaf; log1p: log(1 + C) in the
# bonus); the planner process's rate limiter (planner_window) and mode (lockstep), unused inline.
TREE_PLANNING_FIELDS: dict[str, type] = {
    "planning_steps": int,
    "learning_rate": float,
    "gamma": float,
    "exploration_rate": float,
    "trace_decay": float,
    "planning_action": int,
    "exploration_weight": float,
    "unvisited_count": float,
    "delta_q": int,
    "relative_delta_q": bool,
    "counts_per_cell": bool,
    "log1p": bool,
    "planner_window": int,
    "lockstep": bool,
}
HYPERPARAMETERS = record_dtype(TREE_PLANNING_FIELDS)


@structref.register
class TreePlanningArraysType(StructType):
    pass


class TreePlanningArrays(structref.StructRefProxy):
    """Every field one learning step of ERTSQ / TreeDynaQ touches (n env copies, d dims, A actions, S table rows).

    - the step's (``STEP_FIELDS``: Q, the PRNG, the step buffers, the record :data:`HYPERPARAMETERS`);
    - ``tree``: the tree model's StructRef (:class:`~sb3_ertsq.models.tree.kernels.TreeArrays`);
    - ``recorded_states``: I_R's (:class:`~sb3_ertsq.models.state_memory.StateMemoryArrays`);
    - ``delta_q`` (S, A): ΔQ of eq. 13, |δ| of each pair's latest update (or, with ``delta_q="accumulated"``, the
      |δ| of its real updates since it was last planned);
    - ``cell_plan_counts`` (S, 1 + A), or (1, 1 + A) when unused: C of eq. 13 per cell of discrete(·) instead of per
      leaf (``planning_counts="cell"``), the total in column 0 and action a's in column 1 + a;
    - derived, never saved (:data:`TRANSIENT_FIELDS`): ``leaf_cache`` (the leaf each recorded state was last found in,
      :func:`recorded_state_leaf`), ``representation`` (discrete(·), :mod:`sb3_ertsq.representation.base`), and
      scratch vectors ``mu``, ``next_point`` (d,), ``predicted_delta_q``, ``predicted_targets`` and
      ``predicted_cells`` (A,) (:func:`predicted_delta_q`).
    """


TRANSIENT_FIELDS = (
    "leaf_cache",
    "representation",
    "mu",
    "next_point",
    "predicted_delta_q",
    "predicted_targets",
    "predicted_cells",
)
define_step_struct(
    TreePlanningArrays,
    TreePlanningArraysType,
    ("tree", "recorded_states", "delta_q", "cell_plan_counts", *TRANSIENT_FIELDS),
)


@nb.njit(cache=True, error_model="numpy", inline="always")
def learn_transition(a: Any, state: np.ndarray, action: int, next_state: np.ndarray, reward: float, terminated: bool) -> int:
    """Algorithm 2, steps 4 and 7, for one transition: i_t into I_R, (i_t, a_t, i_{t+1}, r_{t+1}) into the tree.
    Returns i_t's row in I_R (-1 when I_R, full, did not keep it)."""
    n_seen = a.recorded_states.meta[N_SEEN]
    row = state_memory_record(a.recorded_states, state, a.rng)
    if row >= 0 and a.recorded_states.meta[N_SEEN] != n_seen:
        # a new state in this row: its leaf is found again from the root
        a.leaf_cache[row] = 0
    # Update-TreeModel (Algorithm 3); a split gives the new leaves their Q rows where Q is the tree's partition
    n_nodes = a.tree.meta[N_NODES]
    tree_insert(a.tree, state, action, next_state, reward, terminated)
    if a.tree.meta[N_NODES] != n_nodes:
        q_refine(a.q_representation, a.q, n_nodes, a.tree.meta[N_NODES])
    return row


@nb.njit(cache=True, error_model="numpy")
def learn_model(a: Any) -> None:
    """Algorithm 2, steps 4 and 7, for every env copy's transition of this step."""
    for k in range(a.state.shape[0]):
        learn_transition(a, a.state[k], a.actions[k], a.next_state[k], a.rewards[k], a.terminated[k])


@nb.njit(cache=True, error_model="numpy", inline="always")
def recorded_state_leaf(a: Any, row: int) -> int:
    """The leaf holding I_R's state ``row``, found from the leaf it was in last time.

    Splits only ever refine a leaf, so that leaf is an ancestor of the current one and the walk down from it gives
    exactly :func:`~sb3_ertsq.models.tree.kernels.tree_lookup`'s answer — usually in zero steps instead of the tree's
    depth.
    """
    leaf_cache = a.leaf_cache
    point = a.recorded_states.rows[row]
    leaf = descend(a.tree.node_int, a.tree.node_float, leaf_cache[row], point)
    leaf_cache[row] = leaf
    return leaf


@nb.njit(cache=True, error_model="numpy", inline="always")
def draw_recorded_state(a: Any) -> tuple[int, int, int]:
    """Algorithm 4, step 2: a state i_t drawn uniformly from I_R, as (row, its leaf, s_t = discrete(i_t))."""
    row = state_memory_draw(a.recorded_states, a.rng)
    leaf = recorded_state_leaf(a, row)
    return row, leaf, row_of(a.representation, a.recorded_states.rows[row])


@nb.njit(cache=True, error_model="numpy", inline="always")
def simulated_next_cell(a: Any, row: int, leaf: int, action: int) -> tuple[bool, float, bool, int]:
    """(known, r̄, terminal, s_{t+1}) that the tree model predicts for I_R's state ``row`` in ``leaf`` and
    ``action``: i_{t+1} = i_t + μ (eq. 17), kept inside the state space; s_{t+1} is -1 when nothing is known."""
    next_point = a.next_point
    known, reward, terminal = predict_next(
        a.tree.leaf_stats, a.tree.params, a.tree.node_float, leaf, action, a.recorded_states.rows[row], a.mu, next_point
    )
    if not known:
        return False, 0.0, False, -1
    return True, reward, terminal, row_of(a.representation, next_point)


@nb.njit(cache=True, error_model="numpy", inline="always")
def count_planning_step(a: Any, h: Any, leaf: int, s: int, action: int) -> None:
    """One more planning update of ã from ``leaf`` (cell ``s``) for eq. 13's C: per leaf, and per cell with
    ``h.counts_per_cell``."""
    count_planning(a.tree.node_int, leaf, action)
    if h.counts_per_cell:
        cell_plan_counts = a.cell_plan_counts
        cell_plan_counts[s, 0] += 1
        cell_plan_counts[s, 1 + action] += 1


@nb.njit(cache=True, error_model="numpy", inline="always")
def apply_simulated_update(a: Any, h: Any, row: int, s: int, action: int, target: float) -> bool:
    """Algorithm 4, step 6: eq. 3 on (s, ã) toward ``target`` (r̄ + γ max Q at the predicted cell); ΔQ and the
    statistics. False when the update would make Q non-finite (it is then not applied)."""
    point = a.recorded_states.rows[row]
    delta = q_update_toward(a.q_representation, a.q, s, point, action, target, h.learning_rate)
    if not math.isfinite(delta):
        return False
    # ΔQ: this update's |δ|; accumulated: the pair was planned, its account starts again from 0
    a.delta_q[s, action] = 0.0 if h.delta_q == DELTA_Q_ACCUMULATED else abs(delta)
    stats = a.stats
    stats[STAT_PLANNING_TD] += abs(delta)
    stats[STAT_PLANNING_UPDATES] += 1.0
    return True


@nb.njit(cache=True, error_model="numpy")
def simulated_update(a: Any, h: Any, row: int, leaf: int, s: int, action: int) -> bool:
    """Algorithm 4, steps 4-6: predict (μ, r̄) for (i_t, ã), i_{t+1} = i_t + μ (eq. 17), eq. 3 on the cells.

    The planning step is counted for eq. 13 either way (per leaf, and per cell with ``h.counts_per_cell``); when the
    leaf holds no sample of ã nothing is known to simulate, and no Q-update is made. Returns False when the update
    would make Q non-finite (it is then not applied).
    """
    count_planning_step(a, h, leaf, s, action)
    known, reward, terminal, s_next = simulated_next_cell(a, row, leaf, action)
    if not known:
        return True
    target = q_target(a.q_representation, a.q, reward, s_next, a.next_point, terminal, h.gamma)
    return apply_simulated_update(a, h, row, s, action, target)


@nb.njit(cache=True, error_model="numpy")
def simulated_update_predicted(a: Any, h: Any, row: int, leaf: int, s: int, action: int) -> bool:
    """:func:`simulated_update` for the action that eq. 13 chose from :func:`predicted_delta_q` of this same state:
    the prediction and target it made then are the update's (nothing they read has changed since), not made again."""
    count_planning_step(a, h, leaf, s, action)
    if a.predicted_cells[action] < 0:
        return True
    return apply_simulated_update(a, h, row, s, action, a.predicted_targets[action])


@nb.njit(cache=True, error_model="numpy")
def predicted_delta_q(a: Any, h: Any, row: int, leaf: int, s: int) -> np.ndarray:
    """|δ| of eq. 3 for each action as the tree model would simulate it from I_R's state ``row`` now (0 where the
    leaf holds no sample of the action), in the scratch vector ``a.predicted_delta_q``; each action's target and
    s_{t+1} (-1 where nothing is known) in ``a.predicted_targets`` and ``a.predicted_cells``."""
    out, targets, cells = a.predicted_delta_q, a.predicted_targets, a.predicted_cells
    point, next_point, q = a.recorded_states.rows[row], a.next_point, a.q
    for action in range(out.shape[0]):
        known, reward, terminal, s_next = simulated_next_cell(a, row, leaf, action)
        # the target and s_{t+1} kept for the update of the action eq. 13 picks (simulated_update_predicted)
        cells[action] = s_next
        if known:
            target = q_target(a.q_representation, q, reward, s_next, next_point, terminal, h.gamma)
            targets[action] = target
            out[action] = abs(target - q_value(a.q_representation, q, s, point, action))
        else:
            out[action] = 0.0
    return out


@nb.njit(cache=True, error_model="numpy", inline="always")
def planning_action(a: Any, h: Any, row: int, leaf: int, s: int) -> int:
    """Algorithm 4, step 3: the planning action for I_R's state ``row`` (in ``leaf``, cell ``s``)."""
    rng = a.rng
    if h.planning_action == RANDOM_ACTION:
        # tree-based Dyna-Q (ref. [27]): a uniformly random action
        return randint(rng, a.q.shape[1])
    # ERTS-Q: the action-selection function of eq. 13, with C counted per cell or per leaf
    delta_q = predicted_delta_q(a, h, row, leaf, s) if h.delta_q == DELTA_Q_PREDICTED else a.delta_q[s]
    if h.counts_per_cell:
        counts, count_row, first_col = a.cell_plan_counts, s, 1
        total = counts[s, 0]
    else:
        counts, count_row, first_col = a.tree.node_int, leaf, PLAN_COUNT_A
        total = counts[leaf, PLAN_COUNT]
    lam, nu = h.exploration_weight, h.unvisited_count
    return select_action(delta_q, counts, count_row, first_col, total, lam, nu, rng, h.relative_delta_q, h.log1p)


@nb.njit(cache=True, error_model="numpy", inline="always")
def planning_update(a: Any, h: Any) -> bool:
    """One planning update of Algorithm 4 (steps 2-6); False when it would make Q non-finite (not applied)."""
    # step 2: i_t drawn from I_R
    row, leaf, s = draw_recorded_state(a)
    # step 3: the planning action
    action = planning_action(a, h, row, leaf, s)
    # steps 4-6 (where eq. 13 predicted every action's update to choose, the chosen one's prediction is kept)
    if h.planning_action == EQ13_ACTION and h.delta_q == DELTA_Q_PREDICTED:
        return simulated_update_predicted(a, h, row, leaf, s, action)
    return simulated_update(a, h, row, leaf, s, action)


@nb.njit(cache=True, error_model="numpy")
def tree_planning_step(a: Any) -> int:
    """One real step of ERTS-Q or tree-based Dyna-Q over a :class:`TreePlanningArrays`; a fault code or 0."""
    a = borrowed(a)  # nothing below counts references (sb3_ertsq.core.borrow)
    h = a.hyperparameters[0]
    fault = step_fault(a, h)
    if fault:
        return fault
    # Algorithm 2, step 6: eq. 3 on the real transition, keeping |δ| as ΔQ for eq. 13
    real_updates_tracking(a, h, h.delta_q == DELTA_Q_ACCUMULATED)
    # steps 4 and 7: i_t into I_R, the transition into the tree model
    learn_model(a)
    # step 8: Algorithm 4, T planning updates per real step
    for _ in range(h.planning_steps * a.state.shape[0]):
        if not planning_update(a, h):
            return NON_FINITE_PLANNING_UPDATE
    next_actions(a, h)
    return OK
