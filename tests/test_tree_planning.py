"""The planning machinery shared by ERTSQ and TreeDynaQ."""

from __future__ import annotations

import json
import zipfile

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from model_files import data_of, members, rewrite

from sb3_ertsq import ERTSQ
from sb3_ertsq.models.tree.kernels import tree_descend, tree_lookup
from sb3_ertsq.models.tree.model import TreeModel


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
            expected = tree_lookup(model.struct(), points[row])
            cache[row] = tree_descend(model.struct(), cache[row], points[row])
            assert cache[row] == expected
    assert model.n_leaves > 1


def test_a_tree_that_never_splits_is_reported_once():
    """Thresholds that no variance reaches leave one leaf: learn() says so once, naming the parameters and values."""
    model = ERTSQ("MountainCarEnv-v0", seed=0, state_variance_threshold=1e6, reward_variance_threshold=1e6)
    model.learn(15_000)  # not yet "many samples": quiet
    with pytest.warns(
        UserWarning,
        match=r"has not split after 2\d{4} samples .*state_variance_threshold=1e\+06 squared fractions of the range",
    ):
        model.learn(10_000, reset_num_timesteps=False)
    assert model.tree_model.n_leaves == 1
    model.learn(5_000, reset_num_timesteps=False)  # said once: no second warning (warnings are errors in the suite)


def test_a_splitting_tree_is_not_reported():
    model = ERTSQ("MountainCarEnv-v0", seed=0)
    model.learn(25_000)  # warnings are errors in the suite
    assert model.tree_model.n_leaves > 1


# ---------------------------------------------------------------------------------------------------------------
# Extensions beyond the paper: units of σ²_sth, condition 4, scale-free eq. 13
# ---------------------------------------------------------------------------------------------------------------


def test_in_range_units_the_tree_does_not_depend_on_the_grid():
    """With state_variance_units="range" the tree's configuration is the same for any bins of discrete(·), so the
    same transitions build the same tree; in cells it changes with the grid."""
    configs = [ERTSQ("MountainCarEnv-v0", bins=b)._tree_config() for b in (20, 40, 60)]
    for config in configs[1:]:
        assert {k: np.asarray(v).tolist() for k, v in config.items()} == {
            k: np.asarray(v).tolist() for k, v in configs[0].items()
        }
    cells = [ERTSQ("MountainCarEnv-v0", bins=b, state_variance_units="cells")._tree_config() for b in (20, 40)]
    assert not np.array_equal(cells[0]["delta_scale"], cells[1]["delta_scale"])


def test_the_default_threshold_is_table_i_converted():
    """Table I's σ²_sth of 0.032411465 cells² of the 40 x 40 grid, as a squared fraction of the range."""
    default = ERTSQ("MountainCarEnv-v0")
    assert default.state_variance_units == "range"
    assert default.state_variance_threshold * 40**2 == pytest.approx(0.032411465, rel=1e-15)


def test_a_file_written_before_the_extensions_loads_as_it_was(tmp_path):
    """Files without state_variance_units / terminal_variance_threshold / delta_q_scale, and with the shorter tree
    params, measured Δi in cells and had no condition 4: they load so, and go on learning exactly as before."""
    import io

    model = ERTSQ(
        "MountainCarEnv-v0",
        seed=3,
        state_variance_units="cells",
        state_variance_threshold=0.032411465,
        terminal_variance_threshold=None,
    )
    model.learn(3_000)
    model.save(tmp_path / "new.zip")
    raw = (tmp_path / "new.zip").read_bytes()
    data = data_of(raw)
    for name in ("state_variance_units", "terminal_variance_threshold", "delta_q_scale"):
        del data["arguments"][name]
    params_member = next(name for name in members(raw) if name.endswith("tree_params.npy"))
    with zipfile.ZipFile(io.BytesIO(raw)) as archive:
        params = np.load(io.BytesIO(archive.read(params_member)))
    assert params[-1] == np.inf
    shorter = io.BytesIO()
    np.save(shorter, params[:-1])
    old_file = rewrite(raw, {"data": json.dumps(data).encode(), params_member: shorter.getvalue()})
    (tmp_path / "old.zip").write_bytes(old_file)
    old = ERTSQ.load(tmp_path / "old.zip", env="MountainCarEnv-v0")
    assert old.state_variance_units == "cells" and old.terminal_variance_threshold is None
    assert old.delta_q_scale == "absolute"
    again = ERTSQ.load(tmp_path / "new.zip", env="MountainCarEnv-v0")
    old.learn(2_000, reset_num_timesteps=False)
    again.learn(2_000, reset_num_timesteps=False)
    np.testing.assert_array_equal(old.q_table, again.q_table)


def test_terminal_condition_covers_terminal_transitions():
    """CartPole-v1 signals failure only by termination (reward 1 every step): with condition 4 far more of the
    stored terminal transitions fall in leaves that predict termination."""
    bounds = ([-2.4, -3.0, -0.21, -3.5], [2.4, 3.0, 0.21, 3.5])

    def coverage(threshold: float | None) -> float:
        model = ERTSQ(
            "CartPole-v1", bins=[6, 6, 12, 12], bounds=bounds, seed=0, terminal_variance_threshold=threshold, delta_q="latest"
        )
        model.learn(20_000)
        tree = model.tree_model
        samples = tree.samples()
        terminal = samples["terminal"] > 0.5
        covered = [
            tree.predict(state, int(action))[3]
            for state, action in zip(samples["state"][terminal], samples["action"][terminal], strict=True)
        ]
        return float(np.mean(covered))

    without, with_condition = coverage(None), coverage(0.01)
    assert with_condition > 0.5
    assert with_condition > 2 * without


def test_relative_delta_q_makes_eq_13_scale_free():
    """Rewards scaled by 4 (exact in floating point): with delta_q_scale="relative" every choice of eq. 13 is the
    same, so Q is exactly 4x; with the paper's absolute |ΔQ| the choices, and Q, change."""
    from gymnasium.wrappers import TransformReward

    def q_table(scale: float, delta_q_scale: str) -> np.ndarray:
        env = TransformReward(gym.make("MountainCarEnv-v0"), lambda r: scale * r)
        model = ERTSQ(
            env,
            bins=[40, 40],
            seed=5,
            delta_q_scale=delta_q_scale,
            exploration_weight=0.3,
            reward_variance_threshold=0.01 * scale**2,  # condition 3 sees variances scaled by 16
        )
        model.learn(4_000)
        return model.q_table

    np.testing.assert_array_equal(q_table(4.0, "relative"), 4.0 * q_table(1.0, "relative"))
    assert not np.array_equal(q_table(4.0, "absolute"), 4.0 * q_table(1.0, "absolute"))
