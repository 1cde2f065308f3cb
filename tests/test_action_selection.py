"""Eq. 13 (the action selection function of ERTS-Q) and the random planning action of tree-based Dyna-Q."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sb3_ertsq.core.rng import randint, seed_state
from sb3_ertsq.planning.action_selection import action_score, select_action


def pick(delta_q, counts, leaf_count, lam=0.3, nu=0.5, seed=0, rng=None):
    """select_action with C_Node(i, ·) = ``counts`` as the only row of a count table."""
    table = np.asarray(counts).reshape(1, -1)
    rng = seed_state(seed) if rng is None else rng
    return select_action(np.asarray(delta_q, dtype=np.float64), table, 0, 0, leaf_count, lam, nu, rng)


def test_large_delta_q_wins_early():
    """Before any planning (C_Node(i) <= 1) there is no bonus: the largest |ΔQ| wins, whatever its sign."""
    assert pick([0.1, -0.9, 0.5], [0, 0, 0], 0) == 1
    assert pick([0.1, -0.9, 0.5], [1, 0, 0], 1) == 1


def test_least_planned_action_once_delta_q_vanishes():
    """With ΔQ ≈ 0 the bonus sqrt(log C / C_a) prefers the least planned action."""
    assert pick([0.0, 0.0, 0.0], [10, 2, 30], 42) == 1
    assert pick([1e-9, 0.0, 1e-9], [10, 30, 3], 43) == 2


def test_bonus_trades_off_against_delta_q():
    """The bracket of eq. 13 is (1-λ)|ΔQ| + λ sqrt(log C / C_a), checked against a hand computation."""
    delta_q, counts, total, lam, nu = [0.5, 0.2], [8, 1], 9, 0.3, 0.5
    scores = [(1 - lam) * abs(q) + lam * math.sqrt(math.log(total) / c) for q, c in zip(delta_q, counts, strict=True)]
    assert pick(delta_q, counts, total, lam, nu) == int(np.argmax(scores))
    assert action_score(0.5, 8, math.log(9), lam, nu) == pytest.approx(scores[0], rel=1e-15)


def test_nu_replaces_zero_counts():
    """C_Node(i,a) = 0 is replaced by ν: the bonus is sqrt(log C / ν)."""
    log_c = math.log(5)
    assert action_score(0.0, 0, log_c, 0.3, 0.25) == pytest.approx(0.3 * math.sqrt(log_c / 0.25))
    # ν close to 1 makes an unplanned action worth about as much as one planned once
    assert action_score(0.0, 0, log_c, 0.3, 0.999) == pytest.approx(action_score(0.0, 1, log_c, 0.3, 0.5), rel=1e-3)


def test_nu_zero_puts_unplanned_first():
    """ν = 0 gives an unplanned action an infinite bonus once the leaf was planned from (C > 1)."""
    assert pick([100.0, 0.0, 50.0], [3, 0, 3], 6, nu=0.0) == 1
    assert math.isinf(action_score(0.0, 0, math.log(6), 0.3, 0.0))
    # but no bonus at all before that: then ΔQ decides
    assert pick([100.0, 0.0, 50.0], [0, 0, 0], 0, nu=0.0) == 0


def test_lambda_zero_and_one():
    """λ = 0 is greedy in |ΔQ| (no 0·inf), λ = 1 ignores ΔQ."""
    assert pick([0.1, 0.7, 0.3], [0, 5, 5], 10, lam=0.0, nu=0.0) == 1
    assert pick([0.1, 0.7, 0.3], [9, 1, 5], 15, lam=1.0) == 1
    assert pick([9.0, 0.7, 0.3], [1, 9, 5], 15, lam=1.0) == 0


def test_ties_are_broken_uniformly():
    """Tied actions are each chosen about equally often; untied worse ones never."""
    rng = seed_state(7)
    delta_q = np.array([0.5, 0.1, 0.5, 0.5])
    counts = np.zeros(4, dtype=np.int64)
    draws = np.array([pick(delta_q, counts, 0, rng=rng) for _ in range(6000)])
    frequencies = np.bincount(draws, minlength=4) / draws.size
    assert frequencies[1] == 0.0
    assert np.allclose(frequencies[[0, 2, 3]], 1 / 3, atol=0.03)


def test_counts_read_in_place():
    """C_Node(i,a) read at a row and column offset of a larger table (the tree's node_int) gives the same choices and
    draws as the counts alone."""
    rng_a, rng_b = seed_state(3), seed_state(3)
    table = np.zeros((4, 9), dtype=np.int64)
    gen = np.random.default_rng(0)
    for _ in range(300):
        delta_q = gen.integers(0, 3, size=3).astype(np.float64) / 2
        table[2, 6:9] = gen.integers(0, 3, size=3)
        total = int(table[2, 6:9].sum())
        expected = pick(delta_q, table[2, 6:9].copy(), total, 0.4, 0.5, rng=rng_a)
        assert select_action(delta_q, table, 2, 6, total, 0.4, 0.5, rng_b) == expected
    assert np.array_equal(rng_a, rng_b)


def test_random_planning_action_is_uniform():
    """Tree-based Dyna-Q's planning action (randint over the actions) covers every action about equally often."""
    rng = seed_state(1)
    draws = np.array([randint(rng, 4) for _ in range(8000)])
    assert np.allclose(np.bincount(draws, minlength=4) / draws.size, 0.25, atol=0.02)


def test_nan_delta_q_falls_back_to_random():
    """All-NaN scores give a random valid action rather than -1."""
    assert 0 <= pick([np.nan, np.nan], [0, 0], 0) < 2


def test_relative_delta_q_is_scale_free():
    """With relative=True the choice is the same for ΔQ scaled by any c > 0; with the paper's absolute ΔQ it is not."""
    counts = np.array([[9, 1, 0, 0]], dtype=np.int64)  # C_Node(i, ·) = [1, 0, 0] in columns 1-3, C_Node(i) = 4
    delta_q = np.array([0.02, 0.01, 0.015])
    for relative in (True, False):
        chosen = []
        for c in (1.0, 100.0):
            rng = seed_state(1)
            chosen.append(select_action(delta_q * c, counts, 0, 1, 4.0, 0.3, 0.5, rng, relative))
        if relative:
            assert chosen[0] == chosen[1]
        else:
            assert chosen[0] != chosen[1]
