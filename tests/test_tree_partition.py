"""Q on the tree model's partition (``policy_kwargs={"representation": "tree_partition"}``): one row per leaf, new
leaves starting from their parent's values, for the tree methods with the planner inline."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from sb3_ertsq import ERTSQ, PrioritizedERTSQ, QLearning, TreeDynaQ
from sb3_ertsq.models.tree.layout import LEFT, PARENT

PARTITION = {"representation": "tree_partition"}


def test_each_point_reads_the_row_of_its_leaf() -> None:
    model = ERTSQ("MountainCarEnv-v0", seed=1, policy_kwargs=PARTITION, sample_threshold=5, max_leaves=64)
    model.learn(3000)
    tree = model.tree_model
    assert tree.n_leaves > 4 and model.q_table.shape == (127, 3)
    points = np.random.default_rng(0).uniform([-1.2, -0.07], [0.6, 0.07], size=(200, 2))
    leaves = np.array([tree.lookup(point) for point in points])
    values = model.policy.action_values(points, np.zeros(200, dtype=np.int64))
    assert np.array_equal(values, model.q_table[leaves])
    assert np.array_equal(model.predict(points, deterministic=True)[0], np.argmax(model.q_table[leaves], axis=1))


def test_a_split_gives_both_children_their_parents_values() -> None:
    # no planning: after the step that splits, nothing has updated the children yet
    # (ε = 1: a single leaf's greedy policy is one action everywhere, whose samples rarely ask for a split)
    model = TreeDynaQ(
        "MountainCarEnv-v0", seed=2, policy_kwargs=PARTITION, planning_steps=0, sample_threshold=5, exploration_rate=1.0
    )
    model.learn(10)
    splits = 0
    for _ in range(3000):
        nodes = model.tree_model.n_nodes
        model.learn(1, reset_num_timesteps=False)
        node_int = model.tree_model.node_int
        for node in range(nodes, model.tree_model.n_nodes):
            parent = node_int[node, PARENT]
            assert node_int[parent, LEFT] >= 0  # the parent is internal now
            assert np.array_equal(model.q_table[node], model.q_table[parent])
            splits += 1
        if splits >= 10:
            break
    assert splits >= 10


@pytest.mark.parametrize("cls", [ERTSQ, TreeDynaQ, PrioritizedERTSQ])
def test_the_tree_methods_learn_save_and_resume_on_the_partition(cls: type, tmp_path: Any) -> None:
    model = cls("MountainCarEnv-v0", seed=3, policy_kwargs=PARTITION, sample_threshold=5, exploration_rate=0.5)
    model.learn(2000)
    split = cls("MountainCarEnv-v0", seed=3, policy_kwargs=PARTITION, sample_threshold=5, exploration_rate=0.5)
    split.learn(900)
    split.learn(1100, reset_num_timesteps=False)
    assert np.array_equal(split.q_table, model.q_table) and model.tree_model.n_leaves > 1
    model.save(tmp_path / "model.zip")
    loaded = cls.load(tmp_path / "model.zip", env="MountainCarEnv-v0")
    points = np.random.default_rng(1).uniform([-1.2, -0.07], [0.6, 0.07], size=(100, 2))
    assert np.array_equal(loaded.predict(points, deterministic=True)[0], model.predict(points, deterministic=True)[0])
    # the loaded model reads its own live tree as it learns on
    loaded.learn(3000, reset_num_timesteps=False)
    tree = loaded.tree_model
    leaves = np.array([tree.lookup(point) for point in points])
    assert np.array_equal(loaded.policy.action_values(points, np.zeros(100, dtype=np.int64)), loaded.q_table[leaves])


def test_the_partition_is_refused_where_it_cannot_work(tmp_path: Any) -> None:
    with pytest.raises(ValueError, match=r"QLearning learns with the representations \['grid', 'tile_coding'\]"):
        QLearning("MountainCarEnv-v0", policy_kwargs=PARTITION)
    with pytest.raises(ValueError, match="needs planner='inline'"):
        ERTSQ("MountainCarEnv-v0", policy_kwargs=PARTITION, planner="lockstep")
    with pytest.raises(ValueError, match="takes no representation_kwargs"):
        ERTSQ("MountainCarEnv-v0", policy_kwargs={**PARTITION, "representation_kwargs": {"tilings": 2}})
    with pytest.raises(ValueError, match="save the model"):
        ERTSQ("MountainCarEnv-v0", policy_kwargs=PARTITION).policy.save(str(tmp_path / "policy.zip"))
