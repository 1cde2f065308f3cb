"""Compiled pieces shared by every tabular algorithm: the Q-learning update (eq. 3), ε-greedy acting, and the parts of
a step kernel that every algorithm runs the same way (the input check, the real update, the next actions).

Every algorithm's step is ``status = step(a)`` (:mod:`sb3_ertsq.core.structs`): ``a`` is the algorithm's StructRef,
whose fields start with :data:`STEP_FIELDS`; the functions here that take ``a`` read those, and ``h``, the record of
the algorithm's hyperparameters (``h = a.hyperparameters[0]``, :mod:`sb3_ertsq.core.records`), for the fields every
record has: ``learning_rate`` (β), ``gamma`` (γ) and ``exploration_rate`` (ε).
"""

from __future__ import annotations

import math
from typing import Any

import numba as nb
import numpy as np
from numba.experimental import structref

from sb3_ertsq.common.traces import decay_traces, traced_update
from sb3_ertsq.core.faults import (
    DESCRIPTIONS,
    MAX_MAGNITUDE,
    NON_FINITE_OBSERVATION,
    NON_FINITE_PLANNING_UPDATE,
    NON_FINITE_REWARD,
    NON_FINITE_UPDATE,
    OK,
    VALUE_TOO_LARGE,
)
from sb3_ertsq.core.rng import randint, uniform
from sb3_ertsq.core.structs import define_struct
from sb3_ertsq.representation.base import q_adjust, q_max, q_value

# The fields every step's StructRef starts with (n env copies, d state dimensions, S table rows, A actions):
#   q (S, A) the Q-table; rng (4,) the PRNG state; stats (4,) the TD-error accumulators (below);
#   state (n, d) / cell (n,): i_t and s_t, advanced by the kernel; actions (n,): a_t, rewritten by the kernel;
#   next_state, next_cell, reset_state, reset_cell, rewards, terminated: the TransitionSource's buffers;
#   hyperparameters (1,): the algorithm's record (sb3_ertsq.core.records); q_representation: how Q(s, ·) is read
#   from q (sb3_ertsq.representation.base: the grid, or tile coding); dones (n,): the episode ended (terminated or
#   truncated); trace_*: the eligibility traces of trace_decay > 0 (sb3_ertsq.common.traces; empty otherwise).
STEP_FIELDS = (
    "q", "q_representation", "rng", "stats", "state", "cell", "actions", "next_state", "next_cell", "reset_state",
    "reset_cell", "rewards", "terminated", "dones", "hyperparameters", "trace_keys", "trace_values", "trace_counts",
    "trace_slots", "trace_rows", "trace_weights",
)  # fmt: skip

# The record fields every algorithm's has (sb3_ertsq.core.records): β, γ, ε and the trace decay λ of Q(λ)
TABLE_FIELDS: dict[str, type] = {"learning_rate": float, "gamma": float, "exploration_rate": float, "trace_decay": float}

# Slots of the per-model ``stats`` accumulator (float64), read and cleared by the logging callbacks.
STAT_REAL_TD = 0  # Σ |δ| over real updates
STAT_REAL_UPDATES = 1
STAT_PLANNING_TD = 2  # Σ |δ| over planning / replay updates
STAT_PLANNING_UPDATES = 3
N_STATS = 4


@nb.njit(cache=True, error_model="numpy", inline="always")
def q_target(
    representation: Any, q: np.ndarray, r: float, s_next: int, next_point: np.ndarray, terminal: bool, gamma: float
) -> float:
    """The target of eq. 3: r + γ max_a' Q(s', a'), or r alone past a terminal state (s' given as its cell and its
    point, for the representation: :mod:`sb3_ertsq.representation.base`)."""
    target = r
    if not terminal:
        target += gamma * q_max(representation, q, s_next, next_point)
    return target


@nb.njit(cache=True, error_model="numpy", inline="always")
def q_update(
    representation: Any,
    q: np.ndarray,
    s: int,
    point: np.ndarray,
    a: int,
    r: float,
    s_next: int,
    next_point: np.ndarray,
    terminal: bool,
    learning_rate: float,
    gamma: float,
) -> float:
    """eq. 3: Q(s,a) <- Q(s,a) + β(r + γ max_a' Q(s',a') - Q(s,a)). Returns δ.

    s and s' are given as their cells and their points (:mod:`sb3_ertsq.representation.base`); on the grid this is
    one table entry, with tile coding the semi-gradient step over the active tiles. An update whose result would not
    be finite is not applied and returns NaN.
    """
    target = q_target(representation, q, r, s_next, next_point, terminal, gamma)
    return q_update_toward(representation, q, s, point, a, target, learning_rate)


@nb.njit(cache=True, error_model="numpy", inline="always")
def q_update_toward(
    representation: Any, q: np.ndarray, s: int, point: np.ndarray, a: int, target: float, learning_rate: float
) -> float:
    """eq. 3 toward a target already computed (:func:`q_target`): Q(s,a) <- Q(s,a) + β(target - Q(s,a)). Returns
    δ, or NaN for an update whose result would not be finite (then not applied)."""
    current = q_value(representation, q, s, point, a)
    delta = target - current
    step = learning_rate * delta
    if not math.isfinite(current + step):
        return math.nan
    q_adjust(representation, q, s, point, a, current, step)
    return delta


@nb.njit(cache=True, error_model="numpy", inline="always")
def q_update_cells(
    q: np.ndarray, s: int, a: int, r: float, s_next: int, terminal: bool, learning_rate: float, gamma: float
) -> float:
    """eq. 3 on the grid's table, s and s' given as cells alone: the update of the tabular models (the Dyna model's
    and the experience table's transitions hold cells), for algorithms whose Q is on the grid. Returns δ, or NaN
    for an update whose result would not be finite (then not applied)."""
    target = r
    if not terminal:
        best = q[s_next, 0]
        for b in range(1, q.shape[1]):
            if q[s_next, b] > best:
                best = q[s_next, b]
        target += gamma * best
    delta = target - q[s, a]
    value = q[s, a] + learning_rate * delta
    if not math.isfinite(value):
        return math.nan
    q[s, a] = value
    return delta


@nb.njit(cache=True, error_model="numpy", inline="always")
def greedy_action(representation: Any, q: np.ndarray, s: int, point: np.ndarray, rng: np.ndarray) -> int:
    """argmax_a Q(s, a), ties broken uniformly at random (an all-zero table must not favour action 0)."""
    best = q_value(representation, q, s, point, 0)
    n_best = 1
    choice = 0
    for a in range(1, q.shape[1]):
        value = q_value(representation, q, s, point, a)
        if value > best:
            best = value
            n_best = 1
            choice = a
        elif value == best:
            # Reservoir choice among the ties seen so far.
            n_best += 1
            if randint(rng, n_best) == 0:
                choice = a
    return choice


@nb.njit(cache=True, error_model="numpy", inline="always")
def epsilon_greedy(
    representation: Any,
    q: np.ndarray,
    cells: np.ndarray,
    points: np.ndarray,
    exploration_rate: float,
    rng: np.ndarray,
    actions: np.ndarray,
) -> None:
    """ε-greedy(s, Q) of Algorithm 2, step 2, for every env copy."""
    for k in range(cells.shape[0]):
        if uniform(rng) < exploration_rate:
            actions[k] = randint(rng, q.shape[1])
        else:
            actions[k] = greedy_action(representation, q, cells[k], points[k], rng)


def define_step_struct(proxy: type[structref.StructRefProxy], typeclass: type, fields: tuple[str, ...]) -> None:
    """Make ``proxy`` an algorithm's step StructRef: :data:`STEP_FIELDS`, then ``fields`` (the algorithm's own)."""
    define_struct(proxy, typeclass, STEP_FIELDS + tuple(fields))


@nb.njit(cache=True, error_model="numpy")
def step_fault(a: Any, h: Any) -> int:
    """Whether the step's real transitions must be refused, checked before any array is touched (faults module).

    Non-finite rewards or observations (i_{t+1} or the reset observation), ones beyond ±MAX_MAGNITUDE (whose squares
    would overflow the models' statistics), or an eq. 3 update that would not be finite; OK (0) when the step may be
    learnt.
    """
    rewards, next_state, reset_state = a.rewards, a.next_state, a.reset_state
    q, state = a.q, a.state
    for k in range(rewards.shape[0]):
        if not math.isfinite(rewards[k]):
            return NON_FINITE_REWARD
        if abs(rewards[k]) > MAX_MAGNITUDE:
            return VALUE_TOO_LARGE
        for d in range(next_state.shape[1]):
            if not (math.isfinite(next_state[k, d]) and math.isfinite(reset_state[k, d])):
                return NON_FINITE_OBSERVATION
            if abs(next_state[k, d]) > MAX_MAGNITUDE or abs(reset_state[k, d]) > MAX_MAGNITUDE:
                return VALUE_TOO_LARGE
        rep, s, action = a.q_representation, a.cell[k], a.actions[k]
        target = q_target(rep, q, rewards[k], a.next_cell[k], next_state[k], a.terminated[k], h.gamma)
        current = q_value(rep, q, s, state[k], action)
        if not math.isfinite(current + h.learning_rate * (target - current)):
            return NON_FINITE_UPDATE
    return OK


def step_fault_message(
    fault: int,
    source: Any,
    taken: np.ndarray,
    next_best: np.ndarray,
    learning_rate: float,
    gamma: float,
    timestep: int,
) -> str:
    """What :func:`step_fault` (or a planning update) refused at ``timestep``, for the error: which env copy and what
    it gave (``source``: the step's TransitionSource; ``taken``: Q(s_t, a_t) and ``next_best``: max_a Q(s_{t+1}, a)
    of each copy)."""
    rewards = source.rewards
    if fault == NON_FINITE_UPDATE:
        bootstrap = np.where(source.terminated, 0.0, gamma * next_best)
        with np.errstate(over="ignore", invalid="ignore"):
            bad = ~np.isfinite(taken + learning_rate * (rewards + bootstrap - taken))
    else:
        states = np.concatenate([source.next_state, source.reset_state], axis=1)
        with np.errstate(invalid="ignore"):
            bad = ~(np.abs(rewards) <= MAX_MAGNITUDE) | ~np.all(np.abs(states) <= MAX_MAGNITUDE, axis=1)
    copies = np.flatnonzero(bad)
    where = f"env copy {int(copies[0])}" if copies.size else f"one of the {source.n_envs} env copies"
    values = f"reward {rewards.tolist()}, observation {source.next_state.tolist()}"
    unchanged = "" if fault == NON_FINITE_PLANNING_UPDATE else "; the step was not learnt and the model is unchanged by it"
    return f"{where}, at timestep {timestep}: {DESCRIPTIONS[fault]} ({values}){unchanged}"


@nb.njit(cache=True, error_model="numpy", inline="always")
def real_update(a: Any, h: Any, k: int) -> float:
    """eq. 3 on env copy k's real transition (i_t, a_t, r_{t+1}, i_{t+1}); returns δ."""
    return q_update(
        a.q_representation,
        a.q,
        a.cell[k],
        a.state[k],
        a.actions[k],
        a.rewards[k],
        a.next_cell[k],
        a.next_state[k],
        a.terminated[k],
        h.learning_rate,
        h.gamma,
    )


@nb.njit(cache=True, error_model="numpy")
def real_updates(a: Any, h: Any) -> None:
    """Algorithm 2, step 6: eq. 3 on the real transition of every env copy (Watkins's Q(λ) with ``trace_decay``)."""
    stats = a.stats
    for k in range(a.cell.shape[0]):
        delta = abs(traced_update(a, h, k) if h.trace_decay > 0.0 else real_update(a, h, k))
        stats[STAT_REAL_TD] += delta
        stats[STAT_REAL_UPDATES] += 1.0


@nb.njit(cache=True, error_model="numpy")
def real_updates_tracking(a: Any, h: Any, accumulate: bool) -> None:
    """:func:`real_updates`, also keeping |δ| of the latest update of each pair in ``a.delta_q`` (ΔQ of eq. 13), or
    adding it to what the pair has gathered since it was last planned (``accumulate``)."""
    stats, delta_q = a.stats, a.delta_q
    for k in range(a.cell.shape[0]):
        delta = abs(traced_update(a, h, k) if h.trace_decay > 0.0 else real_update(a, h, k))
        if accumulate:
            delta_q[a.cell[k], a.actions[k]] += delta
        else:
            delta_q[a.cell[k], a.actions[k]] = delta
        stats[STAT_REAL_TD] += delta
        stats[STAT_REAL_UPDATES] += 1.0


@nb.njit(cache=True, error_model="numpy", inline="always")
def advance(a: Any) -> None:
    """i_t <- the observation to act from next (i_{t+1}, or the reset observation after an episode end)."""
    # element by element: an array-to-slice copy (``a.state[:] = ...``) makes numba compile its shape-mismatch
    # message, seconds of every cold start (docs/benchmarks.md, cold start)
    cell, state, reset_state = a.cell, a.state, a.reset_state
    for k in range(cell.shape[0]):
        cell[k] = a.reset_cell[k]
        for d in range(state.shape[1]):
            state[k, d] = reset_state[k, d]


@nb.njit(cache=True, error_model="numpy", inline="always")
def next_actions(a: Any, h: Any) -> None:
    """The end of every step: i_t <- the observation to act from next, then ε-greedy actions for it (Algorithm 2,
    step 2)."""
    advance(a)
    q, cell, state, rng, actions = a.q, a.cell, a.state, a.rng, a.actions
    epsilon_greedy(a.q_representation, q, cell, state, h.exploration_rate, rng, actions)
    if h.trace_decay > 0.0:
        decay_traces(a, h)
