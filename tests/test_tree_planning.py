"""The planning machinery shared by ERTSQ and TreeDynaQ."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_ertsq import ERTSQ
from sb3_ertsq.common.tree_kernels import descend, tree_lookup
from sb3_ertsq.common.tree_model import TreeModel


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 3))
def test_leaf_cache_agrees_with_lookup_while_the_tree_splits(seed, n_dims):
    """The walk down from a recorded state's last leaf (recorded_state_leaf) finds the leaf a lookup from the root finds,
    however the tree split in between."""
    rng = np.random.default_rng(seed)
    model = TreeModel(n_dims, 2, np.zeros(n_dims), np.ones(n_dims), 0.05, 4, 0.01, 0.01, memory=400, max_leaves=64)
    points = rng.uniform(0, 1, size=(50, n_dims))
    cache = np.zeros(len(points), dtype=np.int64)
    for _ in range(40):
        for _ in range(25):
            state = rng.uniform(0, 1, n_dims)
            # Δi depends on the region, so leaves keep splitting
            model.insert(state, int(rng.integers(2)), state + np.where(state > 0.5, 0.2, -0.1), float(state[0] > 0.3), False)
        for row in rng.integers(len(points), size=10):
            expected = tree_lookup(model.node_int, model.node_float, points[row])
            cache[row] = descend(model.node_int, model.node_float, cache[row], points[row])
            assert cache[row] == expected
    assert model.n_leaves > 1


def test_a_tree_that_never_splits_is_reported_once():
    """Thresholds that no variance reaches leave one leaf: learn() says so once, naming the parameters and values."""
    model = ERTSQ("MountainCarEnv-v0", seed=0, state_variance_threshold=1e6, reward_variance_threshold=1e6)
    model.learn(15_000)  # not yet "many samples": quiet
    with pytest.warns(UserWarning, match=r"has not split after 2\d{4} samples .*state_variance_threshold=1e\+06 .*bins="):
        model.learn(10_000, reset_num_timesteps=False)
    assert model.tree_model.n_leaves == 1
    model.learn(5_000, reset_num_timesteps=False)  # said once: no second warning (warnings are errors in the suite)


def test_a_splitting_tree_is_not_reported():
    model = ERTSQ("MountainCarEnv-v0", seed=0)
    model.learn(25_000)  # warnings are errors in the suite
    assert model.tree_model.n_leaves > 1
