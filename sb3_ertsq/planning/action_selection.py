"""The planning actions of section 3.3: the action selection function of eq. 13 (ERTS-Q) and the random action
of tree-based Dyna-Q (paper ref. [27]).

Eq. 13 picks, for a state i drawn from I_R whose leaf is Node(i),

    argmax_a  (1 - λ) |ΔQ(s, a)| + λ sqrt(log C_Node(i) / C_Node(i,a))

with C_Node(i) the planning updates made from that leaf, C_Node(i,a) those with action a, and C_Node(i,a) = 0
replaced by ν ∈ [0, 1). What ΔQ is (the caller's choice, see docs/paper-notes.md) enters as the array
``delta_q``; its absolute value is used. Conventions where the formula is undefined:

- log C for C <= 1 is taken as 0: no exploration bonus before the leaf has been planned from twice
  (log 1 = 0 anyway; log 0 is undefined); ``log1p=True`` (ERTSQ's ``exploration_log="log1p"``, a reading of
  ours) uses log(1 + C) instead, so that the bonus is there from the first planning update on;
- ν = 0 with C_Node(i,a) = 0 gives an infinite bonus (unplanned actions first) when log C > 0;
- λ = 0 drops the bonus term entirely (no 0 * inf).

Ties are broken uniformly at random with the caller's PRNG state (sb3_ertsq.core.rng).

|ΔQ| is in reward units and the bonus has none, so a λ tuned for one env's rewards does not transfer to another's.
``relative=True`` (our extension, ERTSQ's ``delta_q_scale="relative"``) divides |ΔQ(s, a)| by max_b |ΔQ(s, b)|:
the argmax is then the same for rewards scaled by any c > 0 (a state whose ΔQ are all 0 keeps them 0).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from sb3_ertsq.core.rng import randint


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


@nb.njit(cache=True, error_model="numpy", inline="always")
def select_action(
    delta_q: np.ndarray,
    counts: np.ndarray,
    row: int,
    first_col: int,
    leaf_count: float,
    lam: float,
    nu: float,
    rng: np.ndarray,
    relative: bool = False,
    log1p: bool = False,
) -> int:
    """eq. 13: the action maximizing (1-λ)|ΔQ(s,a)| + λ sqrt(log C_Node(i) / C_Node(i,a)); ties at random.

    C_Node(i,a) is read in place at ``counts[row, first_col + a]``; with the tree model:
    ``select_action(dq, node_int, leaf, PLAN_COUNT_A, node_int[leaf, PLAN_COUNT], ...)``.

    :param delta_q: ΔQ(s, ·), (A,) float64
    :param counts: the array holding C_Node(i, ·) (int64 or float64, 2-D)
    :param row: its row
    :param first_col: the column of C_Node(i, 0)
    :param leaf_count: C_Node(i)
    :param lam: λ, weight of the exploration term
    :param nu: ν, the stand-in for C_Node(i,a) = 0
    :param rng: PRNG state (int64[4]), drawn from only when actions tie
    :param relative: measure |ΔQ(s, a)| relative to max_b |ΔQ(s, b)| (scale-free; see the module docstring)
    :param log1p: log(1 + C_Node(i)) in the bonus instead of log C_Node(i) (0 for C <= 1)
    """
    if log1p:
        log_count = math.log1p(leaf_count) if leaf_count > 0 else 0.0
    else:
        log_count = math.log(leaf_count) if leaf_count > 1 else 0.0
    scale = 1.0
    if relative:
        largest = 0.0
        for a in range(delta_q.shape[0]):
            largest = max(largest, abs(delta_q[a]))
        if largest > 0.0:
            scale = largest
    best, n_best, chosen = -math.inf, 0, -1
    for a in range(delta_q.shape[0]):
        score = action_score(delta_q[a] / scale, counts[row, first_col + a], log_count, lam, nu)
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
    return chosen
