"""Discrete observation spaces (the toy-text envs): one table row per value, on the uniform grid's path."""

from __future__ import annotations

import itertools
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from hypothesis import given, settings
from hypothesis import strategies as st
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_ertsq import ERTSQ, DynaQ, ERQLearning, PrioritizedERTSQ, QLearning, TreeDynaQ
from sb3_ertsq.common.model_file import DamagedModelFileError, space_from_json, space_to_json
from sb3_ertsq.representation.discrete_spaces import discrete_grid, observation_point, observation_points

TOY_TEXT = {"FrozenLake-v1": 16, "Taxi-v4": 500, "CliffWalking-v1": 48, "Blackjack-v1": 32 * 11 * 2}
TABLE_METHODS = [QLearning, ERQLearning, DynaQ]


@pytest.mark.parametrize("env_id", list(TOY_TEXT))
@pytest.mark.parametrize("cls", TABLE_METHODS)
def test_the_toy_text_envs_learn_with_one_row_per_value(cls: type, env_id: str, tmp_path: Any) -> None:
    """The env's own space is the model's, one Q row per value; predict takes the env's observations, single and
    batched; the file keeps the space."""
    env = gym.make(env_id)
    model = cls(env_id, seed=0).learn(2_000)
    assert model.observation_space == env.observation_space
    assert model.q_table.shape == (TOY_TEXT[env_id], env.action_space.n)
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == () and 0 <= int(action) < env.action_space.n
    batch = model.get_env().reset()
    actions, _ = model.predict(batch, deterministic=True)
    assert actions.shape == (1,)
    model.save(tmp_path / "model")
    loaded = cls.load(tmp_path / "model")
    assert loaded.observation_space == env.observation_space and loaded.env_id == env_id
    assert int(loaded.predict(obs, deterministic=True)[0]) == int(action)


def test_q_learning_finds_the_cliff_walks_shortest_safe_path() -> None:
    """CliffWalking is deterministic: the greedy policy after 20,000 steps walks the edge in 13 steps (return -13)."""
    model = QLearning("CliffWalking-v1", seed=0, learning_rate=0.5, exploration_rate=0.2, gamma=0.95).learn(20_000)
    mean, std = evaluate_policy(model, model.get_env(), n_eval_episodes=3)
    assert (mean, std) == (-13.0, 0.0)


class _BoxFrozenLake(gym.ObservationWrapper):
    """FrozenLake with its cell number as a one-dimensional Box observation."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.observation_space = spaces.Box(0.0, 15.0, shape=(1,), dtype=np.float64)

    def observation(self, observation: Any) -> np.ndarray:
        return np.array([float(observation)])


@pytest.mark.parametrize("cls", TABLE_METHODS)
def test_a_discrete_space_is_the_uniform_grid_with_a_cell_per_value(cls: type) -> None:
    """Not a second code path: FrozenLake learns bit for bit as the same env with Box observations on a grid of one
    cell per value."""
    discrete = cls(gym.make("FrozenLake-v1"), seed=3).learn(3_000)
    boxed = cls(_BoxFrozenLake(gym.make("FrozenLake-v1")), seed=3, bins=16, bounds=([0.0], [16.0])).learn(3_000)
    assert discrete.grid.same_as(boxed.grid)
    np.testing.assert_array_equal(discrete.q_table, boxed.q_table)


def _values(space: spaces.Space) -> list[Any]:
    """Every observation of a small discrete space."""
    if isinstance(space, spaces.Discrete):
        return list(range(int(space.start), int(space.start + space.n)))
    if isinstance(space, spaces.MultiBinary):
        return [np.array(v) for v in itertools.product(range(2), repeat=int(space.n))]
    if isinstance(space, spaces.MultiDiscrete):
        ranges = [range(int(s), int(s + n)) for s, n in zip(space.start, space.nvec, strict=True)]
        return [np.array(v) for v in itertools.product(*ranges)]
    if isinstance(space, spaces.Tuple):
        return list(itertools.product(*(_values(part) for part in space.spaces)))
    keys = list(space.spaces)
    return [dict(zip(keys, v, strict=True)) for v in itertools.product(*(_values(space[key]) for key in keys))]


small_discrete = st.builds(lambda n, start: spaces.Discrete(n, start=start), st.integers(1, 4), st.integers(-3, 3))
small_multi = st.builds(
    lambda pairs: spaces.MultiDiscrete([n for n, _ in pairs], start=[s for _, s in pairs]),
    st.lists(st.tuples(st.integers(1, 3), st.integers(-2, 2)), min_size=1, max_size=3),
)
small_spaces = st.one_of(
    small_discrete,
    small_multi,
    st.integers(1, 4).map(spaces.MultiBinary),
    st.lists(st.one_of(small_discrete, small_multi), min_size=1, max_size=3).map(spaces.Tuple),
    st.dictionaries(st.sampled_from("abcd"), small_discrete, min_size=1, max_size=3).map(spaces.Dict),
)


@settings(max_examples=60, deadline=None)
@given(small_spaces)
def test_every_value_has_its_own_cell_in_mixed_radix_order(space: spaces.Space) -> None:
    """The cells of all the space's values are 0 .. n-1, each once, in the mixed-radix order of the values (first
    value most significant); a batch maps as its values do one by one."""
    grid = discrete_grid(space)
    values = _values(space)
    cells = [grid.cell(observation_point(space, value)) for value in values]
    assert cells == list(range(grid.n_cells)) and len(values) == grid.n_cells
    points = np.stack([observation_point(space, value) for value in values])
    if isinstance(space, spaces.Tuple):
        batch: Any = tuple(np.stack([np.asarray(v[k]) for v in values]) for k in range(len(space.spaces)))
    elif isinstance(space, spaces.Dict):
        batch = {key: np.array([v[key] for v in values]) for key in space.spaces}
    else:
        batch = np.stack([np.asarray(v) for v in values])
    batched, is_batch = observation_points(space, batch)
    assert is_batch and np.array_equal(batched, points)


def test_predict_takes_ints_tuples_dicts_and_their_batches() -> None:
    model = QLearning("Blackjack-v1", seed=0).learn(1_000)
    single, _ = model.predict((14, 10, 0), deterministic=True)
    batch, _ = model.predict((np.array([14, 20]), np.array([10, 3]), np.array([0, 1])), deterministic=True)
    assert single.shape == () and batch.shape == (2,) and batch[0] == single
    with pytest.raises(ValueError, match="a tuple of 3 values"):
        model.predict((14, 10), deterministic=True)
    lake = QLearning("FrozenLake-v1", seed=0)
    assert lake.predict(np.int64(5))[0].shape == () and lake.predict(np.array([0, 5, 6]))[0].shape == (3,)
    with pytest.raises(ValueError, match="an int or a batch of them"):
        lake.predict(np.zeros((2, 2)))


def test_vec_envs_vector_envs_and_gymnasiums_discretize_observation() -> None:
    """An SB3 VecEnv and a gymnasium vector env of a discrete env; gymnasium's own DiscretizeObservation (a
    Discrete(bins**d) space) is a discrete space like any other."""
    for env in (make_vec_env("FrozenLake-v1", 2), gym.make_vec("FrozenLake-v1", 2, vectorization_mode="sync")):
        model = QLearning(env, seed=0).learn(1_000)
        assert model.observation_space == spaces.Discrete(16) and model.n_envs == 2
    wrapped = gym.wrappers.DiscretizeObservation(gym.make("MountainCar-v0"), bins=8)
    model = QLearning(wrapped, seed=0).learn(1_000)
    assert model.observation_space == spaces.Discrete(64) and model.q_table.shape == (64, 3)


@pytest.mark.parametrize("cls", [TreeDynaQ, ERTSQ, PrioritizedERTSQ])
def test_the_tree_methods_refuse_a_discrete_space_naming_the_table_methods(cls: type) -> None:
    with pytest.raises(TypeError, match="discrete, a table already: use QLearning, ERQLearning or DynaQ"):
        cls("FrozenLake-v1")
    with pytest.raises(TypeError, match="discrete, a table already"):
        cls(make_vec_env("Blackjack-v1", 2))


class _BitsEnv(gym.Env):
    observation_space = spaces.MultiBinary(3)
    action_space = spaces.Discrete(2)


class _MixedEnv(gym.Env):
    observation_space = spaces.Tuple([spaces.Discrete(3), spaces.Box(0.0, 1.0, (1,))])
    action_space = spaces.Discrete(2)


def test_bins_bounds_and_too_many_values_are_refused() -> None:
    with pytest.raises(ValueError, match="discrete: the table has one row per value, so bins and bounds do not apply"):
        QLearning("FrozenLake-v1", bins=4)
    assert QLearning(_BitsEnv()).q_table.shape == (8, 2)
    with pytest.raises(TypeError, match="a flat Box observation space, a discrete one"):
        QLearning(_MixedEnv())
    huge = spaces.Tuple([spaces.Discrete(2**21)] * 3)
    with pytest.raises(ValueError, match="has 9223372036854775808 values, more than any table can hold"):
        discrete_grid(huge)


def test_model_files_describe_tuple_and_multidiscrete_spaces_exactly() -> None:
    for space in (
        spaces.Tuple([spaces.Discrete(3, start=-1), spaces.MultiDiscrete([2, 5], start=[0, 4])]),
        spaces.MultiDiscrete([7], start=[2]),
        spaces.Dict({"bits": spaces.MultiBinary(4), "k": spaces.Discrete(2)}),
    ):
        assert space_from_json(space_to_json(space)) == space
    for bad in ({"type": "Tuple", "spaces": []}, {"type": "MultiDiscrete", "nvec": [2, 0], "start": [0, 0]},
                {"type": "MultiDiscrete", "nvec": [2], "start": [0, 1]}, {"type": "MultiBinary", "n": 10**9}):  # fmt: skip
        with pytest.raises(ValueError):
            space_from_json(bad)


def test_a_file_whose_env_space_does_not_fit_its_grid_is_refused(tmp_path: Any) -> None:
    import json
    import zipfile

    QLearning("FrozenLake-v1", seed=0).save(tmp_path / "lake")
    with zipfile.ZipFile(tmp_path / "lake.zip") as archive:
        members = {name: archive.read(name) for name in archive.namelist()}
    data = json.loads(members["data"])
    data["env_observation_space"] = space_to_json(spaces.Discrete(17))
    members["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(tmp_path / "bad.zip", "w") as archive:
        for name, content in members.items():
            archive.writestr(name, content)
    with pytest.raises(DamagedModelFileError, match="does not fit the grid"):
        QLearning.load(tmp_path / "bad.zip")


@pytest.mark.parametrize("env_id", list(TOY_TEXT))
def test_the_toy_text_envs_steps_take_the_compiled_entry_not_the_converting_path(
    env_id: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Each step's values are written into the float64 point and go to the compiled entry directly (int rewards
    included): the converting path, a Python fallback, is never taken."""
    from sb3_ertsq.vec_env.gym_vec_env import GymVecEnv

    def refuse(*args: Any) -> int:
        raise AssertionError("the converting path was taken")

    monkeypatch.setattr(GymVecEnv, "_record_converted", refuse)
    model = QLearning(env_id, seed=0)
    assert isinstance(model.get_env(), GymVecEnv)
    model.learn(500)
    assert model.num_timesteps == 500
