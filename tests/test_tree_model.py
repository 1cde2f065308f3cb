"""The tree model of section 3.2: partition, statistics, split conditions and rules, prediction, persistence."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_ertsq.models.tree.kernels import tree_count_planning, tree_lookup, tree_predict
from sb3_ertsq.models.tree.layout import (
    BOX_LOW,
    LEFT,
    META_SIZE,
    N_NODES,
    PLAN_COUNT,
    PLAN_COUNT_A,
    RIGHT,
    SPLIT_DIM,
    SPLIT_VALUE,
)
from sb3_ertsq.models.tree.model import TreeModel
from sb3_ertsq.models.tree.samples import tree_add_sample
from sb3_ertsq.models.tree.split import tree_insert, tree_split_key, tree_try_split

# ---------------------------------------------------------------------------------------------------------------
# Random insert sequences
# ---------------------------------------------------------------------------------------------------------------


@dataclass
class Case:
    """A model configuration and the transitions fed to it."""

    config: dict
    states: np.ndarray
    actions: np.ndarray
    next_states: np.ndarray
    rewards: np.ndarray
    terminals: np.ndarray
    exact: bool


@st.composite
def cases(draw: st.DrawFn, max_inserts: int = 200) -> Case:
    n_dims = draw(st.integers(1, 3))
    n_actions = draw(st.integers(2, 4))
    n = draw(st.integers(1, max_inserts) | st.integers(max_inserts // 2, max_inserts))
    seed = draw(st.integers(0, 2**32 - 1))
    # exact: states and Δi on a dyadic grid, so sums are exact and ties are real; else continuous values
    exact = draw(st.booleans())
    config = {
        "n_dims": n_dims,
        "n_actions": n_actions,
        "low": [-1.0] * n_dims,
        "high": [2.0] * n_dims,
        "delta_scale": draw(st.sampled_from([0.5, 1.0, 2.0])),
        "sample_threshold": draw(st.integers(0, 6)),
        "state_variance_threshold": draw(st.sampled_from([0.0, 0.01, 0.05, 0.5])),
        "reward_variance_threshold": draw(st.sampled_from([0.0, 0.1, 1.0, math.inf])),
        "split_rule": draw(st.sampled_from(["aom", "mor", "uss"])),
        "memory": draw(st.integers(3, 60)),
        "max_leaves": draw(st.integers(1, 24)),
        # condition 4 (ours): off (inf, the paper's tree) or on
        "terminal_variance_threshold": draw(st.sampled_from([math.inf, math.inf, 0.0, 0.05, 0.2])),
    }
    gen = np.random.default_rng(seed)
    # states a little beyond the bounds too, to exercise clipping
    states = gen.uniform(-1.2, 2.2, size=(n, n_dims))
    if exact:
        states = np.round(states * 8) / 8
    actions = gen.integers(0, n_actions, size=n)
    # Δi piecewise constant per action and region (x_0 < 0.5), plus noise on some samples
    levels = gen.integers(-4, 5, size=(n_actions, 2, n_dims)) / 4
    region = (states[:, 0] >= 0.5).astype(int)
    delta = levels[actions, region]
    noisy = gen.random(n) < 0.3
    noise = gen.integers(-2, 3, size=(n, n_dims)) / 4 if exact else gen.normal(0, 0.3, size=(n, n_dims))
    delta = delta + noisy[:, None] * noise
    # multiples of 0.5 in both modes: reward sums are exact (reference_split relies on it)
    rewards = np.where(region == 1, 1.0, -1.0) * (actions % 2) + (gen.random(n) < 0.2) * 0.5
    terminals = gen.random(n) < 0.1
    return Case(config, states, actions, states + delta, rewards, terminals, exact)


def py_lookup(model: TreeModel, points: np.ndarray) -> np.ndarray:
    """An independent, vectorized descent: left when x[split_dim] <= split_value."""
    node = np.zeros(len(points), dtype=np.int64)
    while True:
        inner = model.node_int[node, LEFT] >= 0
        if not inner.any():
            return node
        dims = model.node_int[node, SPLIT_DIM]
        go_left = points[np.arange(len(points)), np.maximum(dims, 0)] <= model.node_float[node, SPLIT_VALUE]
        child = np.where(go_left, model.node_int[node, LEFT], model.node_int[node, RIGHT])
        node = np.where(inner, child, node)


def boxes(model: TreeModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    leaves = model.leaf_ids()
    d = model.n_dims
    return leaves, model.node_float[leaves, BOX_LOW : BOX_LOW + d], model.node_float[leaves, BOX_LOW + d :]


def in_box(low: np.ndarray, high: np.ndarray, x: np.ndarray, root_low: np.ndarray) -> np.ndarray:
    """Boxes are (low, high] per dimension, closed below on the root's lower bound."""
    return np.all(((x > low) | ((x == low) & (low == root_low))) & (x <= high), axis=-1)


def feed(model: TreeModel, case: Case, upto: int | None = None) -> list[bool]:
    splits = []
    for k in range(len(case.actions) if upto is None else upto):
        splits.append(
            model.insert(case.states[k], int(case.actions[k]), case.next_states[k], case.rewards[k], bool(case.terminals[k]))
        )
    return splits


def brute_force_stats(model: TreeModel) -> np.ndarray:
    """leaf_stats recomputed from the stored samples."""
    samples = model.samples()
    out = np.zeros_like(model.leaf_stats)
    d = model.n_dims
    delta = samples["delta"] / model.delta_scale
    for k in range(model.n_samples):
        row = out[samples["leaf"][k], samples["action"][k]]
        row[0] += 1
        row[1 : 1 + d] += delta[k]
        row[1 + d : 1 + 2 * d] += delta[k] ** 2
        row[1 + 2 * d] += samples["reward"][k]
        row[2 + 2 * d] += samples["reward"][k] ** 2
        row[3 + 2 * d] += samples["terminal"][k]
    return out


@settings(max_examples=80, deadline=None)
@given(case=cases())
def test_leaves_partition_the_space(case):
    """Every point lands in exactly one leaf whose box holds it; the boxes' volumes sum to the root's, no overlap."""
    model = TreeModel(**case.config)
    feed(model, case)
    leaves, low, high = boxes(model)
    root_low, root_high = model.low, model.high
    gen = np.random.default_rng(0)
    points = gen.uniform(-1.5, 2.5, size=(300, model.n_dims))
    # points exactly on split values and on the bounds exercise the closed upper sides
    inner = np.flatnonzero(model.node_int[: model.n_nodes, LEFT] >= 0)
    for node in inner:
        p = gen.uniform(-1.0, 2.0, size=(4, model.n_dims))
        p[:, model.node_int[node, SPLIT_DIM]] = model.node_float[node, SPLIT_VALUE]
        points = np.vstack([points, p])
    points = np.vstack([points, np.tile(root_low, (1, 1)), np.tile(root_high, (1, 1))])
    clipped = np.clip(points, root_low, root_high)
    found = np.array([model.lookup(p) for p in points])
    assert np.array_equal(found, py_lookup(model, clipped))
    hits = in_box(low[None], high[None], clipped[:, None], root_low)
    assert np.all(hits.sum(axis=1) == 1), "each point in exactly one leaf box"
    assert np.array_equal(leaves[np.argmax(hits, axis=1)], found), "and it is the leaf lookup returns"
    volumes = np.prod(high - low, axis=1)
    assert volumes.sum() == pytest.approx(np.prod(root_high - root_low), rel=1e-9)
    for i in range(len(leaves)):
        overlap = np.prod(np.clip(np.minimum(high[i], high) - np.maximum(low[i], low), 0, None), axis=1)
        overlap[i] = 0.0
        assert np.all(overlap == 0.0)
    assert model.n_leaves == len(leaves) <= case.config["max_leaves"]
    assert model.depth == max(int(model.node_int[leaf, 4]) for leaf in leaves)


@settings(max_examples=80, deadline=None)
@given(case=cases())
def test_leaf_statistics_equal_brute_force(case):
    """Leaf sums equal a recomputation over the stored samples (the last ``memory`` ones), each in lookup's leaf."""
    model = TreeModel(**case.config)
    feed(model, case)
    memory = case.config["memory"]
    samples = model.samples()
    kept = slice(max(0, len(case.actions) - memory), len(case.actions))
    clipped = np.clip(case.states[kept], model.low, model.high)
    assert np.array_equal(samples["state"], clipped), "FIFO ring: the most recent samples, oldest first"
    assert np.array_equal(samples["action"], case.actions[kept])
    assert np.allclose(samples["delta"], case.next_states[kept] - case.states[kept], rtol=1e-12, atol=1e-12)
    assert np.array_equal(samples["leaf"], [model.lookup(s) for s in samples["state"]])
    expected = brute_force_stats(model)
    assert np.allclose(model.leaf_stats, expected, rtol=1e-9, atol=1e-9)
    if case.exact:
        assert np.array_equal(model.leaf_stats, expected), "dyadic data: sums stay exact under subtraction"


# ---------------------------------------------------------------------------------------------------------------
# An independent reading of the split procedure
# ---------------------------------------------------------------------------------------------------------------


def purity(n1: float, n2: float) -> float:
    """eq. 9 over the two groups of one side."""
    total = n1 + n2
    return sum(n / total * math.log(n / total) for n in (n1, n2) if n > 0)


# Rounding. With exact (dyadic) data every sum is exact, so the model's values equal these bit for bit and a
# value exactly at a threshold is a real tie. Rewards are multiples of 0.5 in every case, so the reward sums, the
# reward variance and the mean reward are exact in both modes too. MOR and USS values come from the samples' min
# and max through the same float operations here and in the model. What is left, with continuous data, is the
# variance of Δi (E[x²] - E[x]² cancels: a leaf of constant dynamics gets ~1e-16, or exactly 0, depending on the
# order of the sums), the mean Δi of the classification and AOM's group means: a comparison with one of those
# within TOL (equality included: 0 here may be 4e-16 there) can go either way in the model.
TOL = 1e-9


def reference_split(
    model: TreeModel, leaf: int, states, deltas, rewards, exact: bool, terminals=None
) -> tuple[str, tuple | None]:
    """("no" | "none" | "split" | "ambiguous", (dim, value)) for the samples of (leaf, a) after an insert.

    A condition or a d_max that rounding can decide either way is followed both ways: the verdict is
    "ambiguous" only if the outcome (split or not, and where) depends on it.
    """
    cfg = model.config
    n = len(rewards)
    if not n > cfg["sample_threshold"]:
        return "no", None
    close = (lambda v, t: abs(v - t) < TOL) if not exact else (lambda v, t: False)
    t_s = cfg["state_variance_threshold"]
    var_d = [max(math.fsum(deltas[:, d] ** 2) / n - (math.fsum(deltas[:, d]) / n) ** 2, 0.0) for d in range(model.n_dims)]
    var_r = max(math.fsum(rewards**2) / n - (math.fsum(rewards) / n) ** 2, 0.0)
    # condition 2 per dimension: surely above σ²_sth, or possibly (rounding)
    maybe = [v > t_s or close(v, t_s) for v in var_d]
    surely = [v > t_s and not close(v, t_s) for v in var_d]
    cond3 = var_r > cfg["reward_variance_threshold"]
    terminals = np.zeros(n) if terminals is None else np.asarray(terminals, dtype=np.float64)
    p_terminal = math.fsum(terminals) / n
    cond4 = p_terminal * (1.0 - p_terminal) > cfg["terminal_variance_threshold"]
    # classification by Δi_d (d), by reward (n_dims), by the terminal flag (n_dims + 1) or no split (None)
    keys: list[int | None] = []
    if any(maybe):
        # d_max: the dimension of maximum variance, ties -> lower d; with continuous data any within TOL of the top
        top = max(v for v, m in zip(var_d, maybe, strict=True) if m)
        tied = [d for d in range(model.n_dims) if maybe[d] and (var_d[d] == top or close(var_d[d], top))]
        keys += tied[:1] if exact else tied
    if not any(surely):
        keys.append(model.n_dims if cond3 else (model.n_dims + 1 if cond4 else None))
    outcomes = [_reference_outcome(model, leaf, states, deltas, rewards, exact, key, terminals) for key in keys]
    # "no" and "none" both mean no split
    if any(verdict == "ambiguous" for verdict, _ in outcomes) or len({(v == "split", c) for v, c in outcomes}) > 1:
        return "ambiguous", None
    return outcomes[0]


def _reference_outcome(model: TreeModel, leaf: int, states, deltas, rewards, exact: bool, key: int | None, terminals):
    """The split of (leaf, a) classified by ``key`` (Δi_key, reward when key = n_dims, the terminal flag when
    key = n_dims + 1; None: no split)."""
    if key is None:
        return "no", None
    cfg = model.config
    close = (lambda v, t: abs(v - t) < TOL) if not exact else (lambda v, t: False)
    # Fig. 4: classify by Δi of the dimension of maximum variance, or by reward
    values = deltas[:, key] if key < model.n_dims else (rewards if key == model.n_dims else terminals)
    if values.min() == values.max():
        return "none", None  # one group is empty whatever the rounding of the mean
    mean = math.fsum(values) / len(values)
    if key < model.n_dims and any(close(v, mean) for v in values):
        return "ambiguous", None
    group2 = values > mean
    if group2.all() or not group2.any():
        return "none", None
    box_low, box_high = model.leaf_box(leaf)
    candidates = []
    for d in range(model.n_dims):
        x = states[:, d]
        lo, hi = x.min(), x.max()
        if hi == lo:
            continue
        range_d = (hi - lo) / (model.high[d] - model.low[d])
        if cfg["split_rule"] == "aom":
            split_values = [(math.fsum(x[~group2]) / (~group2).sum() + math.fsum(x[group2]) / group2.sum()) / 2]
        elif cfg["split_rule"] == "mor":
            split_values = [(lo + hi) / 2]
        else:
            split_values = [lo + (hi - lo) * z / 4 for z in (1, 2, 3)]
        for sv in split_values:
            # AOM's group means are rounded differently in the model: a sample or a box side at sv is a coin toss
            if cfg["split_rule"] == "aom" and any(close(v, sv) for v in (*x, box_low[d], box_high[d])):
                return "ambiguous", None
            left = x <= sv
            if left.any() and (~left).any() and box_low[d] < sv < box_high[d]:
                score = (
                    purity((left & ~group2).sum(), (left & group2).sum())
                    + purity((~left & ~group2).sum(), (~left & group2).sum())
                ) / range_d
                candidates.append((score, range_d, d, sv))
    if not candidates:
        return "none", None
    best = max(candidates, key=lambda c: (c[0], c[1], -c[2], -c[3]))
    if any(0 < abs(c[0] - best[0]) < 1e-9 for c in candidates):
        return "ambiguous", None
    return "split", (best[2], float(best[3]))


@settings(max_examples=80, deadline=None)
@given(case=cases())
def test_split_happens_exactly_when_the_conditions_hold(case):
    """After every insert: split iff condition 1 and (2 or 3 or our 4), a valid candidate and room, at eq. 11's choice."""
    model = TreeModel(**case.config)
    memory = case.config["memory"]
    ring: deque = deque(maxlen=memory)
    checked = 0
    for k in range(len(case.actions)):
        state, action = np.clip(case.states[k], model.low, model.high), int(case.actions[k])
        delta = (case.next_states[k] - case.states[k]) / model.delta_scale
        ring.append((state, action, delta, case.rewards[k], float(case.terminals[k])))
        leaf = model.lookup(state)
        stored = [s for s in ring if s[1] == action]
        stored_states = np.array([s[0] for s in stored])
        mine = py_lookup(model, stored_states) == leaf
        verdict, choice = reference_split(
            model,
            leaf,
            stored_states[mine],
            np.array([s[2] for s in stored])[mine],
            np.array([s[3] for s in stored])[mine],
            case.exact,
            np.array([s[4] for s in stored])[mine],
        )
        room = model.n_leaves < case.config["max_leaves"]
        split = model.insert(case.states[k], action, case.next_states[k], case.rewards[k], bool(case.terminals[k]))
        if verdict == "ambiguous":
            continue
        checked += 1
        assert split == (verdict == "split" and room), (k, verdict, room)
        if split:
            assert model.node_int[leaf, SPLIT_DIM] == choice[0]
            assert model.node_float[leaf, SPLIT_VALUE] == pytest.approx(choice[1], rel=1e-12, abs=1e-12)
    assert checked >= len(case.actions) // 2


# ---------------------------------------------------------------------------------------------------------------
# Hand examples of the split rules (eq. 7, 19, 20) and of eq. 11
# ---------------------------------------------------------------------------------------------------------------


def hand_model(split_rule: str, n_th: int = 3) -> TreeModel:
    return TreeModel(2, 2, [0.0, 0.0], [4.0, 4.0], 1.0, n_th, 0.1, math.inf, split_rule=split_rule, memory=100)


def feed_hand(model: TreeModel, xs: list[float], ys: list[float], dxs: list[float]) -> list[bool]:
    """Samples of action 0 at (x, y) with Δi = (dx, 0) and reward 0."""
    return [model.insert([x, y], 0, [x + dx, y], 0.0, False) for x, y, dx in zip(xs, ys, dxs, strict=True)]


# Four samples at x = 0.5, 1.5, 2.5, 3.5 (y = 2 for all: no candidate in y). Δx = 0, 0, 0, 1: mean 0.25,
# σ² = 0.25 - 0.0625 = 0.1875 > 0.1 and N = 4 > 3 on the 4th insert. Group 1 (Δx <= 0.25): x = 0.5, 1.5, 2.5.
HAND_X, HAND_Y, HAND_DX = [0.5, 1.5, 2.5, 3.5], [2.0] * 4, [0.0, 0.0, 0.0, 1.0]


@pytest.mark.parametrize(
    ("rule", "expected"),
    [
        # eq. 7: (mean(0.5, 1.5, 2.5) + mean(3.5)) / 2 = (1.5 + 3.5) / 2
        ("aom", 2.5),
        # eq. 19: (0.5 + 3.5) / 2, the only candidate
        ("mor", 2.0),
        # eq. 20: 0.5 + 3 z / 4 = 1.25, 2.0, 2.75; only 2.75 separates the groups (purity 0, the maximum)
        ("uss", 2.75),
    ],
)
def test_split_rules_match_hand_computation(rule, expected):
    """AOM, MOR and USS split at the values of eq. 7, 19 and 20 computed by hand."""
    model = hand_model(rule)
    assert feed_hand(model, HAND_X, HAND_Y, HAND_DX) == [False, False, False, True]
    assert model.node_int[0, SPLIT_DIM] == 0
    assert model.node_float[0, SPLIT_VALUE] == expected
    left, right = model.node_int[0, LEFT], model.node_int[0, RIGHT]
    assert model.leaf_box(left)[1].tolist() == [expected, 4.0]
    assert model.leaf_box(right)[0].tolist() == [expected, 0.0]


def test_uss_candidates_and_scores():
    """USS scores each of its three values with eq. 9-11: purity sums / range_d, by hand."""
    model = hand_model("uss", n_th=10)
    feed_hand(model, HAND_X, HAND_Y, HAND_DX)
    table = model.split_candidates(0, 0)
    range_x = (3.5 - 0.5) / 4.0
    # 1.25: left {g1}, right {g1, g1, g2}; 2.0: left {g1, g1}, right {g1, g2}; 2.75: pure
    expected = [purity(2, 1) / range_x, purity(1, 1) / range_x, 0.0]
    assert [row["value"] for row in table] == [1.25, 2.0, 2.75]
    assert [row["score"] for row in table] == pytest.approx(expected, rel=1e-12)
    assert all(row["valid"] and row["dim"] == 0 for row in table)


def test_eq11_range_weighting_picks_the_wide_dimension():
    """Eq. 11 divides the purity sum by range_d: a purer split in a narrow dimension loses to a wide one."""
    model = TreeModel(2, 1, [0.0, 0.0], [1.0, 1.0], 1.0, 5, 0.1, math.inf, split_rule="aom", memory=100)
    # group 1 (Δx = 0): (0.40, 0.0), (0.41, 0.1), (0.42, 0.9); group 2 (Δx = 1): (0.43, 0.2), (0.49, 1.0), (0.50, 0.8)
    xs = [0.40, 0.41, 0.42, 0.43, 0.49, 0.50]
    ys = [0.0, 0.1, 0.9, 0.2, 1.0, 0.8]
    dxs = [0.0, 0.0, 0.0, 1.0, 1.0, 1.0]
    splits = [model.insert([x, y], 0, [x + dx, y], 0.0, False) for x, y, dx in zip(xs, ys, dxs, strict=True)]
    # the 6th sample makes N = 6 > 5; before it the root is split-checked on fewer samples
    assert splits == [False] * 5 + [True]
    # x: AOM (0.41 + 0.47333) / 2 = 0.441667 -> left {g1, g1, g1, g2}, right {g2, g2}: purity -0.5623, range 0.1
    # y: AOM (0.3333 + 0.6667) / 2 = 0.5    -> left {g1, g1, g2}, right {g1, g2, g2}: purity -1.2730, range 1.0
    score_x = (purity(3, 1) + purity(0, 2)) / 0.1
    score_y = (purity(2, 1) + purity(1, 2)) / 1.0
    assert score_x < score_y and purity(3, 1) > purity(2, 1) + purity(1, 2), "eq. 10 alone would pick x"
    assert model.node_int[0, SPLIT_DIM] == 1
    assert model.node_float[0, SPLIT_VALUE] == pytest.approx(0.5, rel=1e-12)


def test_reward_classification_when_only_condition_3_holds():
    """With Δi constant but rewards varied, samples are classified by r <= mean reward (Fig. 4's fallback)."""
    model = TreeModel(1, 1, [0.0], [1.0], 1.0, 3, 0.1, 0.5, split_rule="aom", memory=100)
    xs, rewards = [0.1, 0.2, 0.7, 0.8], [0.0, 0.0, 2.0, 2.0]
    splits = [model.insert([x], 0, [x + 0.25], r, False) for x, r in zip(xs, rewards, strict=True)]
    assert splits == [False, False, False, True]
    assert tree_split_key(model.leaf_stats, model.params, 1, 0) == -1
    # AOM on x: (0.15 + 0.75) / 2
    assert model.node_float[0, SPLIT_VALUE] == pytest.approx(0.45, rel=1e-12)


def test_no_split_without_valid_candidate_or_room():
    """High variance at a single point (no candidate) or a full tree (max_leaves) means no split."""
    model = TreeModel(1, 1, [0.0], [1.0], 1.0, 1, 0.1, math.inf, memory=100)
    # the same state with different outcomes: range 0, no candidate
    assert not any(model.insert([0.5], 0, [0.5 + dx], 0.0, False) for dx in (0.0, 1.0, 0.0, 1.0))
    assert tree_split_key(model.leaf_stats, model.params, 0, 0) == 0
    full = TreeModel(1, 1, [0.0], [1.0], 1.0, 1, 0.1, math.inf, memory=100, max_leaves=1)
    assert not any(full.insert([x], 0, [x + (x > 0.5)], 0.0, False) for x in (0.1, 0.2, 0.8, 0.9, 0.7))
    assert full.n_leaves == 1


def test_children_inherit_samples_of_all_actions_and_planning_counts():
    """A split moves the parent's samples of every action to the children and copies its planning counts."""
    model = TreeModel(1, 2, [0.0], [1.0], 1.0, 3, 0.1, math.inf, memory=100)
    for x in (0.1, 0.3, 0.6, 0.9):
        model.insert([x], 1, [x + 0.5], 1.0, False)
    for _ in range(3):
        tree_count_planning(model.struct(), 0, 1)
    tree_count_planning(model.struct(), 0, 0)
    before = model.n_samples
    assert feed_hand_1d(model, [0.2, 0.3, 0.7, 0.8], [0.0, 0.0, 1.0, 1.0]) == [False, False, False, True]
    for child in (model.node_int[0, LEFT], model.node_int[0, RIGHT]):
        assert model.node_int[child, PLAN_COUNT] == 4
        assert model.node_int[child, PLAN_COUNT_A : PLAN_COUNT_A + 2].tolist() == [1, 3]
    counts = sum(leaf.counts for leaf in model.leaves())
    assert counts.tolist() == [4, 4] and model.n_samples == before + 4
    assert np.allclose(model.leaf_stats, brute_force_stats(model))
    assert not model.leaf_stats[0].any(), "the parent, now internal, keeps no sums"


def feed_hand_1d(model: TreeModel, xs: list[float], dxs: list[float]) -> list[bool]:
    return [model.insert([x], 0, [x + dx], 0.0, False) for x, dx in zip(xs, dxs, strict=True)]


# ---------------------------------------------------------------------------------------------------------------
# Prediction on a linear system
# ---------------------------------------------------------------------------------------------------------------


def test_linear_system_recovered_and_splitting_stops():
    """Two regions with constant Δi: predictions are exact after enough samples and splitting stops once pure."""
    gen = np.random.default_rng(0)
    positions = np.array([0.125, 0.375, 0.625, 0.875])
    # action 0 moves +0.25 left of 0.5 and -0.125 right of it; action 1 moves +0.0625 everywhere
    delta = {0: lambda x: 0.25 if x < 0.5 else -0.125, 1: lambda x: 0.0625}
    model = TreeModel(1, 2, [0.0], [1.0], 0.25, 3, 0.01, math.inf, memory=200)

    def run(steps):
        splits = 0
        for x, a in zip(gen.choice(positions, steps), gen.integers(0, 2, steps), strict=True):
            splits += model.insert([x], int(a), [x + delta[int(a)](x)], -1.0 if x < 0.5 else 1.0, False)
        return splits

    assert run(1000) >= 1
    leaves_after_learning = model.n_leaves
    assert run(3000) == 0, "pure leaves never split again"
    assert model.n_leaves == leaves_after_learning
    for x in positions:
        for a in (0, 1):
            known, mu, reward, terminal = model.predict([x], a)
            assert known and not terminal
            assert mu.tolist() == [delta[a](x)], "exact: dyadic values, exact sums"
            assert reward == (-1.0 if x < 0.5 else 1.0)
    assert all(np.all(leaf.var_delta[leaf.counts > 0] == 0.0) for leaf in model.leaves())


def test_continuous_linear_system_is_recovered_away_from_the_boundary():
    """With continuous states, pure leaves (one region) predict the region's Δi exactly in original units."""
    gen = np.random.default_rng(1)
    model = TreeModel(2, 1, [0.0, 0.0], [1.0, 1.0], [0.5, 0.25], 10, 0.01, math.inf, memory=5000, max_leaves=200)
    for x in gen.uniform(0, 1, size=(20000, 2)):
        step = np.array([0.25, -0.125]) if x[0] < 0.5 else np.array([-0.5, 0.0625])
        model.insert(x, 0, x + step, 0.0, False)
    pure = [leaf for leaf in model.leaves() if leaf.counts[0] > 0 and np.all(leaf.var_delta[0] == 0.0)]
    covered = sum(np.prod(leaf.high - leaf.low) for leaf in pure)
    assert covered > 0.9
    for x in ([0.1, 0.5], [0.9, 0.2]):
        known, mu, _, _ = model.predict(x, 0)
        assert known and mu.tolist() == ([0.25, -0.125] if x[0] < 0.5 else [-0.5, 0.0625])


def test_unknown_action_and_terminal_prediction():
    """A leaf without samples of an action predicts known=False; terminal is predicted by majority."""
    model = TreeModel(1, 3, [0.0], [1.0], 1.0, 100, 0.1, 0.1, memory=10)
    assert model.predict([0.5], 2) == (False, pytest.approx(np.zeros(1)), 0.0, False)
    for terminal in (True, True, False):
        model.insert([0.5], 1, [0.6], 1.0, terminal)
    known, mu, reward, terminal = model.predict([0.2], 1)
    assert known and terminal and reward == 1.0 and mu[0] == pytest.approx(0.1)
    mu_out = np.empty(1)
    assert tree_predict(model.struct(), np.array([0.2]), 0, mu_out) == (
        False,
        0.0,
        False,
    )


def test_kernels_compose_like_tree_insert():
    """tree_add_sample + tree_split_key + tree_try_split (the per-step kernel pattern) equals tree_insert."""
    case_gen = np.random.default_rng(5)
    a, b = (TreeModel(2, 3, [0, 0], [1, 1], 0.1, 5, 0.05, 0.1, memory=300) for _ in range(2))
    for _ in range(3000):
        s = case_gen.uniform(0, 1, 2)
        act = int(case_gen.integers(3))
        s2 = s + (0.1 if s[0] < 0.3 else -0.05) * (act + 1)
        r = float(s[1] > 0.6)
        split_a = tree_insert(a.struct(), s, act, s2, r, False)
        leaf = tree_add_sample(b.struct(), s, act, s2, r, False)
        split_b = tree_split_key(b.leaf_stats, b.params, leaf, act) >= 0 and tree_try_split(b.struct(), leaf, act)
        assert split_a == split_b
        if case_gen.random() < 0.3:
            leaf = tree_lookup(a.struct(), s)
            tree_count_planning(a.struct(), leaf, act)
            tree_count_planning(b.struct(), leaf, act)
    assert a.n_leaves > 10
    for name, array in a.arrays().items():
        assert np.array_equal(array, b.arrays()[name]), name


def test_long_runs_keep_sums_accurate():
    """Over many evictions of large and small values the incremental sums stay at a brute-force recomputation."""
    gen = np.random.default_rng(2)
    model = TreeModel(1, 2, [0.0], [1.0], 1e-3, 10**9, 0.1, 0.1, memory=257)
    for k in range(40000):
        big = k < 20000
        x = gen.uniform()
        model.insert([x], k % 2, [x + gen.normal(0, 10.0 if big else 1e-3)], gen.normal(100.0 if big else 0.0, 1.0), False)
    assert np.allclose(model.leaf_stats, brute_force_stats(model), rtol=1e-9, atol=1e-9)


# ---------------------------------------------------------------------------------------------------------------
# Persistence and validation
# ---------------------------------------------------------------------------------------------------------------


def grown_model() -> TreeModel:
    model = TreeModel(2, 3, [-1.0, 0.0], [1.0, 2.0], [0.1, 0.2], 4, 0.05, 0.5, split_rule="uss", memory=150)
    gen = np.random.default_rng(3)
    for _ in range(600):
        s = gen.uniform([-1, 0], [1, 2])
        a = int(gen.integers(3))
        model.insert(s, a, s + (0.2 if s[0] > 0 else -0.1) * (a - 1), float(s[1] > 1), bool(gen.random() < 0.05))
        if gen.random() < 0.2:
            tree_count_planning(model.struct(), model.lookup(s), a)
    assert model.n_leaves > 5
    return model


def test_from_arrays_round_trip():
    """from_arrays(arrays(), **config) restores equal arrays, and both models then evolve identically."""
    model = grown_model()
    restored = TreeModel.from_arrays(model.arrays(), **model.config)
    for name, array in model.arrays().items():
        assert np.array_equal(array, restored.arrays()[name]) and array is not restored.arrays()[name]
    shared = TreeModel.from_arrays(model.arrays(), copy=False, **model.config)
    assert shared.node_int is model.node_int
    for s in np.random.default_rng(4).uniform([-1, 0], [1, 2], size=(200, 2)):
        assert model.insert(s, 1, s + 0.3, 1.0, False) == restored.insert(s, 1, s + 0.3, 1.0, False)
    for name, array in model.arrays().items():
        assert np.array_equal(array, restored.arrays()[name])


def damage(model: TreeModel, name: str, index, value) -> dict[str, np.ndarray]:
    arrays = {key: value.copy() for key, value in model.arrays().items()}
    arrays[name][index] = value
    return arrays


def test_from_arrays_refuses_damaged_arrays():
    """Wrong shapes or dtypes, out-of-range children, NaN bounds, broken lists or sums are refused by name."""
    model = grown_model()
    internal = int(np.flatnonzero(model.node_int[: model.n_nodes, LEFT] >= 0)[0])
    leaf = int(model.leaf_ids()[0])
    cases = {
        "child index": damage(model, "node_int", (internal, LEFT), 10**6),
        "child pair": damage(model, "node_int", (internal, RIGHT), model.node_int[internal, LEFT] + 2),
        "split dim": damage(model, "node_int", (internal, SPLIT_DIM), 7),
        "NaN bounds": damage(model, "node_float", (0, BOX_LOW), np.nan),
        "split outside box": damage(model, "node_float", (internal, SPLIT_VALUE), 5.0),
        "sample leaf": damage(model, "sample_int", (0, 0), internal),
        "list link": damage(model, "sample_int", (3, 3), 3),
        "sums": damage(model, "leaf_stats", (leaf, 0, 1), 123.0),
        "count": damage(model, "leaf_stats", (leaf, 0, 0), 1e6),
        "n_nodes": damage(model, "meta", N_NODES, model.n_nodes + 2),
        "planning": damage(model, "node_int", (leaf, PLAN_COUNT), -1),
        "params": damage(model, "params", 1, 0.7),
    }
    for what, arrays in cases.items():
        with pytest.raises(ValueError, match="tree arrays"):
            TreeModel.from_arrays(arrays, **model.config)
            pytest.fail(what)
    with pytest.raises(ValueError, match="shape"):
        TreeModel.from_arrays({**model.arrays(), "meta": np.zeros(META_SIZE + 1, dtype=np.int64)}, **model.config)
    with pytest.raises(TypeError, match="dtype"):
        TreeModel.from_arrays({**model.arrays(), "node_int": model.node_int.astype(np.int32)}, **model.config)
    with pytest.raises(ValueError, match="missing"):
        TreeModel.from_arrays({"meta": model.meta}, **model.config)
    with pytest.raises(ValueError, match="root"):
        TreeModel.from_arrays(model.arrays(), **{**model.config, "high": [1.0, 3.0]})


@pytest.mark.parametrize(
    ("changes", "error", "match"),
    [
        ({"n_dims": 0}, ValueError, "n_dims"),
        ({"n_actions": 2.5}, TypeError, "n_actions"),
        ({"low": [0.0]}, ValueError, "low"),
        ({"high": [1.0, np.inf]}, ValueError, "high"),
        ({"high": [1.0, -1.0]}, ValueError, "greater"),
        ({"delta_scale": [1.0, 0.0]}, ValueError, "delta_scale"),
        ({"sample_threshold": -1}, ValueError, "sample_threshold"),
        ({"state_variance_threshold": np.nan}, ValueError, "state_variance_threshold"),
        ({"reward_variance_threshold": "1"}, TypeError, "reward_variance_threshold"),
        ({"split_rule": "median"}, ValueError, "split_rule"),
        ({"memory": 0}, ValueError, "memory"),
        ({"max_leaves": True}, TypeError, "max_leaves"),
    ],
)
def test_arguments_are_validated(changes, error, match):
    """Every bad constructor argument raises an error naming it."""
    config = {
        "n_dims": 2,
        "n_actions": 2,
        "low": [0.0, 0.0],
        "high": [1.0, 1.0],
        "delta_scale": [0.1, 0.1],
        "sample_threshold": 1,
        "state_variance_threshold": 0.1,
        "reward_variance_threshold": 0.1,
    }
    with pytest.raises(error, match=match):
        TreeModel(**{**config, **changes})


def test_method_inputs_are_validated():
    """States of the wrong size or not finite, and actions out of range, are refused."""
    model = TreeModel(2, 2, [0, 0], [1, 1], 0.1, 1, 0.1, 0.1)
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        model.insert([0.5], 0, [0.5, 0.5], 0.0, False)
    with pytest.raises(ValueError, match="finite"):
        model.insert([0.5, np.nan], 0, [0.5, 0.5], 0.0, False)
    with pytest.raises(ValueError, match=r"action must be in \[0, 1\]"):
        model.predict([0.5, 0.5], 2)
    with pytest.raises(TypeError, match="action"):
        model.predict([0.5, 0.5], 1.0)  # type: ignore[arg-type]


def test_introspection():
    """leaves(), partition_2d() and the counters describe the tree consistently."""
    model = grown_model()
    leaves = model.leaves()
    boxes_2d = model.partition_2d()
    assert len(leaves) == model.n_leaves == len(boxes_2d)
    assert np.array_equal(boxes_2d[:, :2], np.array([leaf.low for leaf in leaves]))
    assert sum(int(leaf.counts.sum()) for leaf in leaves) == model.n_samples == 150
    assert model.n_inserts == 600 and model.depth == max(leaf.depth for leaf in leaves)
    with_samples = [leaf for leaf in leaves if leaf.counts[1] > 1]
    leaf = with_samples[0]
    known, mu, reward, _ = model.predict((leaf.low + leaf.high) / 2, 1)
    assert known and np.allclose(mu, leaf.mean_delta[1]) and reward == pytest.approx(leaf.mean_reward[1])
    with pytest.raises(ValueError, match="dims"):
        model.partition_2d((0, 2))
    assert "n_leaves" in repr(model)


def test_condition_4_splits_where_only_termination_differs():
    """Same Δi and reward everywhere, terminal only for x > 0.6: the paper's tree stays one leaf and predicts
    "not terminal" everywhere (majority); with condition 4 the tree splits there and predicts termination."""
    xs = np.linspace(0.01, 0.99, 60)
    off = TreeModel(1, 1, [0.0], [1.0], 1.0, 5, 0.1, 0.1, memory=100)
    on = TreeModel(1, 1, [0.0], [1.0], 1.0, 5, 0.1, 0.1, memory=100, terminal_variance_threshold=0.01)
    for model in (off, on):
        for x in xs:
            model.insert([x], 0, [x + 0.01], -1.0, bool(x > 0.6))
    assert off.n_leaves == 1
    assert not any(off.predict([x], 0)[3] for x in xs)
    assert on.n_leaves > 1
    predicted = np.array([on.predict([x], 0)[3] for x in xs])
    # all 23 terminal samples are covered but at most one at the boundary, whose leaf is too small (N_th) to split
    assert np.sum(predicted != (xs > 0.6)) <= 1


def test_condition_4_is_off_by_default_and_validated():
    model = TreeModel(1, 1, [0.0], [1.0], 1.0, 1, 0.1, 0.1)
    assert model.terminal_variance_threshold == math.inf
    assert model.params[-1] == math.inf
    with pytest.raises(ValueError, match="terminal_variance_threshold"):
        TreeModel(1, 1, [0.0], [1.0], 1.0, 1, 0.1, 0.1, terminal_variance_threshold=-0.1)
