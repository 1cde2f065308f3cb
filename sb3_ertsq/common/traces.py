"""Eligibility traces for the real updates: Watkins's Q(λ) with replacing traces (Sutton & Barto 2018, sections
12.7 and 12.10), ``trace_decay`` λ > 0; λ = 0 is eq. 3 itself and takes none of this code.

Each env copy keeps its own trace: a short list of (table row, action) keys with their trace z. A real transition
(s_t, a_t, r_{t+1}, s_{t+1}) gives δ = r + γ max_a' Q(s', a') - Q(s, a) as eq. 3 does; the active rows of (s_t, a_t)
get z = their weight (replacing traces: 1 for a grid cell, a leaf or each of the k tiles), and every traced entry
moves by β δ z / n_active, so the entry of (s_t, a_t) itself moves exactly as eq. 3's update does. After the next
action is chosen, the traces decay by γλ when a_{t+1} is greedy and are cut when it explores (Watkins: the return
after an exploratory action is not the greedy policy's) or when the episode ended. A trace below
:data:`TRACE_CUTOFF` is dropped, and a full list (:data:`TRACE_CAPACITY` entries per env copy) drops its smallest.

The planning and replay updates of the other algorithms stay one-step: traces follow the real experience, whose
order they need.
"""

from __future__ import annotations

import math
from typing import Any

import numba as nb
import numpy as np

from sb3_ertsq.representation.base import active_rows, q_max, q_value

# Traces below this are dropped: (γλ)^n falls under it after n = log(1e-3) / log(γλ) steps (66 for γλ = 0.9)
TRACE_CUTOFF = 1e-3
# Entries per env copy (a full list drops its smallest; with k tiles per state that is TRACE_CAPACITY / k states)
TRACE_CAPACITY = 1024


def trace_arrays(n_envs: int, n_keys: int, n_active: int, traced: bool) -> dict[str, np.ndarray]:
    """The trace fields of a step (:data:`~sb3_ertsq.common.kernels.STEP_FIELDS`), for a table of ``n_keys`` =
    rows x actions entries: empty when nothing is traced. ``trace_slots[k, key]`` is 1 + the entry of ``key`` in env
    copy k's list (0: none), so that a visit finds its entry at once."""
    capacity, keys = (TRACE_CAPACITY, n_keys) if traced else (0, 0)
    return {
        "trace_keys": np.zeros((n_envs, capacity), dtype=np.int64),
        "trace_values": np.zeros((n_envs, capacity)),
        "trace_counts": np.zeros(n_envs, dtype=np.int64),
        "trace_slots": np.zeros((n_envs, keys), dtype=np.int32),
        "trace_rows": np.zeros(n_active, dtype=np.int64),
        "trace_weights": np.zeros(n_active),
    }


@nb.njit(cache=True, error_model="numpy", inline="always")
def _replace(a: Any, k: int, key: int, value: float) -> None:
    """z(key) <- value in env copy k's list (added when absent; a full list gives up its smallest entry)."""
    slot = a.trace_slots[k, key]
    if slot:
        a.trace_values[k, slot - 1] = value
        return
    count = a.trace_counts[k]
    if count < a.trace_keys.shape[1]:
        a.trace_keys[k, count] = key
        a.trace_values[k, count] = value
        a.trace_slots[k, key] = count + 1
        a.trace_counts[k] = count + 1
        return
    smallest = 0
    for e in range(1, count):
        if a.trace_values[k, e] < a.trace_values[k, smallest]:
            smallest = e
    a.trace_slots[k, a.trace_keys[k, smallest]] = 0
    a.trace_keys[k, smallest] = key
    a.trace_values[k, smallest] = value
    a.trace_slots[k, key] = smallest + 1


@nb.njit(cache=True, error_model="numpy", inline="always")
def _clear(a: Any, k: int) -> None:
    """Env copy k's trace emptied (its entries' slots too)."""
    for e in range(a.trace_counts[k]):
        a.trace_slots[k, a.trace_keys[k, e]] = 0
    a.trace_counts[k] = 0


@nb.njit(cache=True, error_model="numpy")
def traced_update(a: Any, h: Any, k: int) -> float:
    """Watkins's Q(λ) step on env copy k's real transition (module docstring); returns δ, or NaN when the update of
    (s_t, a_t) would not be finite (then nothing is applied)."""
    rep, q = a.q_representation, a.q
    s, point, action = a.cell[k], a.state[k], a.actions[k]
    target = h.gamma * q_max(rep, q, a.next_cell[k], a.next_state[k]) if not a.terminated[k] else 0.0
    target += a.rewards[k]
    current = q_value(rep, q, s, point, action)
    delta = target - current
    step = h.learning_rate * delta
    if not math.isfinite(current + step):
        return math.nan
    n_actions = q.shape[1]
    n = active_rows(rep, point, a.trace_rows, a.trace_weights)
    for j in range(n):
        _replace(a, k, a.trace_rows[j] * n_actions + action, a.trace_weights[j])
    share = step / n
    for e in range(a.trace_counts[k]):
        key = a.trace_keys[k, e]
        q[key // n_actions, key % n_actions] += share * a.trace_values[k, e]
    return delta


@nb.njit(cache=True, error_model="numpy")
def decay_traces(a: Any, h: Any) -> None:
    """After a_{t+1} is chosen: γλ decay where it is greedy, a cut where it explores or the episode ended."""
    rep, q = a.q_representation, a.q
    for k in range(a.trace_counts.shape[0]):
        if a.dones[k]:
            _clear(a, k)
            continue
        best = q_max(rep, q, a.cell[k], a.state[k])
        if q_value(rep, q, a.cell[k], a.state[k], a.actions[k]) < best:
            _clear(a, k)  # Watkins: an exploratory action ends the greedy return
            continue
        factor = h.gamma * h.trace_decay
        kept = 0
        for e in range(a.trace_counts[k]):
            key = a.trace_keys[k, e]
            value = a.trace_values[k, e] * factor
            if value >= TRACE_CUTOFF:
                a.trace_keys[k, kept] = key
                a.trace_values[k, kept] = value
                a.trace_slots[k, key] = kept + 1
                kept += 1
            else:
                a.trace_slots[k, key] = 0
        a.trace_counts[k] = kept
