"""Compiled pieces shared by every tabular algorithm: the Q-learning update (eq. 3) and ε-greedy acting."""

from __future__ import annotations

import numba as nb
import numpy as np

from sb3_ertsq.common.rng import randint, uniform

# Slots of the per-model ``stats`` accumulator (float64), read and cleared by the logging callbacks.
STAT_REAL_TD = 0  # Σ |δ| over real updates
STAT_REAL_UPDATES = 1
STAT_PLANNING_TD = 2  # Σ |δ| over planning / replay updates
STAT_PLANNING_UPDATES = 3
N_STATS = 4


@nb.njit(cache=True, error_model="numpy")
def q_update(
    q: np.ndarray, s: int, a: int, r: float, s_next: int, terminal: bool, learning_rate: float, gamma: float
) -> float:
    """eq. 3: Q(s,a) <- (1-β)Q(s,a) + β(r + γ max_a' Q(s',a')); no bootstrap past a terminal state. Returns δ."""
    target = r
    if not terminal:
        best = q[s_next, 0]
        for b in range(1, q.shape[1]):
            if q[s_next, b] > best:
                best = q[s_next, b]
        target += gamma * best
    delta = target - q[s, a]
    q[s, a] += learning_rate * delta
    return delta


@nb.njit(cache=True, error_model="numpy")
def greedy_action(q: np.ndarray, s: int, rng: np.ndarray) -> int:
    """argmax_a Q(s, a), ties broken uniformly at random (an all-zero table must not favour action 0)."""
    best = q[s, 0]
    n_best = 1
    choice = 0
    for a in range(1, q.shape[1]):
        value = q[s, a]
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


@nb.njit(cache=True, error_model="numpy")
def epsilon_greedy(q: np.ndarray, cells: np.ndarray, exploration_rate: float, rng: np.ndarray, actions: np.ndarray) -> None:
    """ε-greedy(s, Q) of Algorithm 2, step 2, for every env copy."""
    for k in range(cells.shape[0]):
        if uniform(rng) < exploration_rate:
            actions[k] = randint(rng, q.shape[1])
        else:
            actions[k] = greedy_action(q, cells[k], rng)


@nb.njit(cache=True, error_model="numpy")
def advance(state: np.ndarray, cell: np.ndarray, reset_state: np.ndarray, reset_cell: np.ndarray) -> None:
    """i_t <- the observation to act from next (i_{t+1}, or the reset observation after an episode end)."""
    state[:] = reset_state
    cell[:] = reset_cell


@nb.njit(cache=True, error_model="numpy")
def real_updates(
    q: np.ndarray,
    cell: np.ndarray,
    actions: np.ndarray,
    rewards: np.ndarray,
    next_cell: np.ndarray,
    terminated: np.ndarray,
    learning_rate: float,
    gamma: float,
    stats: np.ndarray,
) -> None:
    """Algorithm 2, step 6: eq. 3 on the real transition of every env copy."""
    for k in range(cell.shape[0]):
        delta = q_update(q, cell[k], actions[k], rewards[k], next_cell[k], terminated[k], learning_rate, gamma)
        stats[STAT_REAL_TD] += abs(delta)
        stats[STAT_REAL_UPDATES] += 1.0


@nb.njit(cache=True, error_model="numpy")
def real_updates_tracking(
    q: np.ndarray,
    cell: np.ndarray,
    actions: np.ndarray,
    rewards: np.ndarray,
    next_cell: np.ndarray,
    terminated: np.ndarray,
    learning_rate: float,
    gamma: float,
    stats: np.ndarray,
    delta_q: np.ndarray,
) -> None:
    """:func:`real_updates`, also keeping |δ| of the latest update of each pair in ``delta_q`` (ΔQ of eq. 13)."""
    for k in range(cell.shape[0]):
        delta = q_update(q, cell[k], actions[k], rewards[k], next_cell[k], terminated[k], learning_rate, gamma)
        delta_q[cell[k], actions[k]] = abs(delta)
        stats[STAT_REAL_TD] += abs(delta)
        stats[STAT_REAL_UPDATES] += 1.0
