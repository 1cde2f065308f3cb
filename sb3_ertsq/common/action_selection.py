"""The planning actions of section 3.3: the action selection function of eq. 13 (ERTS-Q) and the random action
of tree-based Dyna-Q (paper ref. [27]).

Eq. 13 picks, for a state i drawn from I_R whose leaf is Node(i),

    argmax_a  (1 - λ) |ΔQ(s, a)| + λ sqrt(log C_Node(i) / C_Node(i,a))

with C_Node(i) the planning updates made from that leaf, C_Node(i,a) those with action a, and C_Node(i,a) = 0
replaced by ν ∈ [0, 1). What ΔQ is (the caller's choice, see docs/paper-notes.md) enters as the array
``delta_q``; its absolute value is used. Conventions where the formula is undefined:

- log C for C <= 1 is taken as 0: no exploration bonus before the leaf has been planned from twice
  (log 1 = 0 anyway; log 0 is undefined);
- ν = 0 with C_Node(i,a) = 0 gives an infinite bonus (unplanned actions first) when log C > 0;
- λ = 0 drops the bonus term entirely (no 0 * inf).

Ties are broken uniformly at random with the caller's PRNG state (sb3_ertsq.common.rng).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from sb3_ertsq.common.rng import randint


@nb.njit(cache=True, error_model="numpy")
def action_score(delta_q: float, count_a: float, log_count: float, lam: float, nu: float) -> float:
    """The bracket of eq. 13 for one action."""
    # exploitation: the size of the temporal-difference change
    score = (1.0 - lam) * abs(delta_q)
    if lam == 0.0 or log_count == 0.0:
        return score
    # exploration: C_Node(i,a) = 0 is replaced by ν
    count = count_a if count_a > 0 else nu
    if count <= 0.0:
        return math.inf
    return score + lam * math.sqrt(log_count / count)


@nb.njit(cache=True, error_model="numpy")
def select_action(
    delta_q: np.ndarray, leaf_action_counts: np.ndarray, leaf_count: float, lam: float, nu: float, rng: np.ndarray
) -> int:
    """eq. 13: the action maximizing (1-λ)|ΔQ(s,a)| + λ sqrt(log C_Node(i) / C_Node(i,a)); ties at random.

    :param delta_q: ΔQ(s, ·), (A,) float64
    :param leaf_action_counts: C_Node(i, ·), (A,) (int64 or float64)
    :param leaf_count: C_Node(i)
    :param lam: λ, weight of the exploration term
    :param nu: ν, the stand-in for C_Node(i,a) = 0
    :param rng: PRNG state (int64[4]), drawn from only when actions tie
    """
    counts = np.ascontiguousarray(leaf_action_counts).reshape((1, leaf_action_counts.shape[0]))
    return select_action_row(delta_q, counts, 0, 0, leaf_count, lam, nu, rng)


@nb.njit(cache=True, error_model="numpy")
def select_action_row(
    delta_q: np.ndarray,
    counts: np.ndarray,
    row: int,
    first_col: int,
    leaf_count: float,
    lam: float,
    nu: float,
    rng: np.ndarray,
) -> int:
    """eq. 13 (:func:`select_action`) reading C_Node(i,a) in place at ``counts[row, first_col + a]``, without a view.

    With the tree model: ``select_action_row(dq, node_int, leaf, PLAN_COUNT_A, node_int[leaf, PLAN_COUNT], ...)``.
    The same draws as :func:`select_action` on the same counts.
    """
    log_count = math.log(leaf_count) if leaf_count > 1 else 0.0
    best, n_best, chosen = -math.inf, 0, -1
    for a in range(delta_q.shape[0]):
        score = action_score(delta_q[a], counts[row, first_col + a], log_count, lam, nu)
        if score > best:
            best, n_best, chosen = score, 1, a
        elif score == best:
            # a uniform choice among the tied actions (reservoir sampling: the k-th replaces with probability 1/k)
            n_best += 1
            if randint(rng, n_best) == 0:
                chosen = a
    if n_best == 0:
        # every score NaN: no preference
        chosen = randint(rng, delta_q.shape[0])
    # every array used last here, in one block: numba then drops the reference counting of the arguments
    _ = delta_q.size + counts.size + rng.size
    return chosen


@nb.njit(cache=True, error_model="numpy")
def random_action(n_actions: int, rng: np.ndarray) -> int:
    """Tree-based Dyna-Q's planning action: uniform over the n_actions actions."""
    return randint(rng, n_actions)


def check_action_selection(lam: float, nu: float) -> tuple[float, float]:
    """λ and ν validated: λ in [0, 1] (the paper states [0, 0.5) but uses 0.9 in Table III), ν in [0, 1)."""
    for name, value in (("lam", lam), ("nu", nu)):
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise TypeError(f"{name} must be a real number, got {value!r}")
    if not 0.0 <= lam <= 1.0:
        raise ValueError(f"lam (λ of eq. 13) must be in [0, 1], got {lam}")
    if not 0.0 <= nu < 1.0:
        raise ValueError(f"nu (ν of eq. 13) must be in [0, 1), got {nu}")
    return float(lam), float(nu)
