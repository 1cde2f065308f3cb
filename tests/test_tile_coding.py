"""Tile coding (sb3_ertsq.representation.tile_coding): its rows, its Q-function in compiled code, and every
algorithm that learns with it (``policy_kwargs={"representation": "tile_coding"}``)."""

from __future__ import annotations

import math
import warnings
from typing import Any

import gymnasium as gym
import numba as nb
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_ertsq import ERTSQ, DynaQ, ERQLearning, PrioritizedERTSQ, QLearning, TreeDynaQ
from sb3_ertsq.common.kernels import q_update
from sb3_ertsq.common.model_file import DamagedModelFileError
from sb3_ertsq.representation.base import q_max, q_value, q_values
from sb3_ertsq.representation.factory import make_representation
from sb3_ertsq.representation.tile_coding import TileCoding
from sb3_ertsq.representation.uniform_grid import UniformGrid

TILES = {"representation": "tile_coding", "representation_kwargs": {"tilings": 4, "tiles": 6}}


@nb.njit
def _compiled_values(representation: Any, q: np.ndarray, point: np.ndarray, out: np.ndarray) -> float:
    q_values(representation, q, 0, point, out)
    return q_max(representation, q, 0, point)


@nb.njit
def _compiled_value(representation: Any, q: np.ndarray, point: np.ndarray, action: int) -> float:
    return q_value(representation, q, 0, point, action)


@nb.njit
def _compiled_update(
    representation: Any, q: np.ndarray, point: np.ndarray, action: int, reward: float, learning_rate: float
) -> float:
    # a terminal transition: the target is the reward alone
    return q_update(representation, q, 0, point, action, reward, 0, point, True, learning_rate, 1.0)


def coding(draw: Any) -> TileCoding:
    d = draw(st.integers(1, 3))
    tiles = draw(st.lists(st.integers(1, 7), min_size=d, max_size=d))
    low = np.array(draw(st.lists(st.floats(-5, 5), min_size=d, max_size=d)))
    width = np.array(draw(st.lists(st.floats(0.5, 10), min_size=d, max_size=d)))
    size = draw(st.one_of(st.none(), st.integers(1, 50)))
    return TileCoding(draw(st.integers(1, 8)), tiles, low, low + width, size=size)


@st.composite
def coding_and_points(draw: Any) -> tuple[TileCoding, np.ndarray]:
    tc = coding(draw)
    n = draw(st.integers(1, 6))
    # points inside and outside the box
    points = np.array([[draw(st.floats(lo - 2, hi + 2)) for lo, hi in zip(tc.low, tc.high, strict=True)] for _ in range(n)])
    return tc, points


@settings(max_examples=60, deadline=None)
@given(coding_and_points())
def test_every_point_activates_one_tile_of_each_tiling(case: tuple[TileCoding, np.ndarray]) -> None:
    tc, points = case
    rows, weights = tc.rows(points)
    assert rows.shape == (len(points), tc.tilings) and np.all(weights == 1.0)
    assert np.all((rows >= 0) & (rows < tc.n_rows))
    if tc.size is None:
        # tiling j's tiles are rows [j T, (j + 1) T)
        assert np.all(rows // tc.tiling_size == np.arange(tc.tilings))
    # beyond the box, a point is in the edge tiles however far out it lies
    side = np.sign(points - (tc.low + tc.high) / 2)
    far, farther = tc.rows(tc.high + 2 + 1e3 * side)[0], tc.rows(tc.high + 2 + 2e3 * side)[0]
    assert np.array_equal(far, farther)


@settings(max_examples=40, deadline=None)
@given(coding_and_points())
def test_compiled_q_values_are_the_python_ones_to_the_bit(case: tuple[TileCoding, np.ndarray]) -> None:
    tc, points = case
    q = np.random.default_rng(0).normal(size=(tc.n_rows, 3))
    python = tc.action_values(q, points, np.zeros(len(points), dtype=np.int64))
    out = np.empty(3)
    for n, point in enumerate(points):
        best = _compiled_values(tc.kernel(), q, point, out)
        assert out.tolist() == python[n].tolist() and best == python[n].max()
        assert _compiled_value(tc.kernel(), q, point, 1) == python[n, 1]


def test_a_point_shares_tiles_with_its_neighbours_in_proportion_to_their_distance() -> None:
    tc = TileCoding(8, 10, [0.0], [1.0])
    base = tc.rows(np.array([[0.5]]))[0][0]
    for shift, shared in [(0.0, 8), (0.0125, 7), (0.05, 4), (0.0875, 1), (0.1, 0), (0.3, 0)]:
        other = tc.rows(np.array([[0.5 + shift]]))[0][0]
        assert len(set(base) & set(other)) == shared, shift


def test_an_update_moves_q_by_beta_delta_and_generalizes_by_the_shared_tiles() -> None:
    tc = TileCoding(8, 10, [0.0], [1.0])
    q = np.zeros((tc.n_rows, 2))
    x, y = np.array([0.5]), np.array([0.55])
    delta = _compiled_update(tc.kernel(), q, x, 1, 2.0, 0.5)
    assert delta == 2.0
    assert _compiled_value(tc.kernel(), q, x, 1) == pytest.approx(1.0)  # β δ = 0.5 · 2
    assert _compiled_value(tc.kernel(), q, y, 1) == pytest.approx(1.0 * 4 / 8)  # 4 of 8 tiles shared
    assert _compiled_value(tc.kernel(), q, x, 0) == 0.0  # other actions untouched


def test_an_update_that_would_not_be_finite_is_refused() -> None:
    tc = TileCoding(2, 3, [0.0], [1.0])
    q = np.full((tc.n_rows, 1), 1e308)
    assert math.isnan(_compiled_update(tc.kernel(), q, np.array([0.5]), 0, 1e308, 1.0))
    assert np.all(q == 1e308)


def test_hashing_keeps_every_row_in_range_and_is_deterministic() -> None:
    tc = TileCoding(8, 20, [0.0] * 4, [1.0] * 4, size=1024)
    points = np.random.default_rng(1).uniform(-0.1, 1.1, size=(500, 4))
    rows = tc.rows(points)[0]
    assert rows.min() >= 0 and rows.max() < 1024 and len(np.unique(rows)) > 900
    assert np.array_equal(rows, TileCoding(8, 20, [0.0] * 4, [1.0] * 4, size=1024).rows(points)[0])


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        ({"tilings": 0}, ValueError, r"tilings must be an int in \[1, 4096\]"),
        ({"tiles": [3]}, ValueError, "tiles has 1 entries but the observation has 2 dimensions"),
        ({"tiles": 2.5}, TypeError, "tiles must be an int or a sequence of ints"),
        ({"size": 0}, ValueError, "size must be None or an int"),
        ({"tiles": 2**30}, ValueError, "hash them into fewer rows with size="),
        ({"offsets": 1}, ValueError, r"unknown tile coding arguments \['offsets'\]; allowed"),
    ],
)
def test_bad_tile_coding_arguments_are_refused_naming_them(kwargs: dict, error: type, match: str) -> None:
    with pytest.raises(error, match=match):
        make_representation("tile_coding", kwargs, UniformGrid(4, [0.0, 0.0], [1.0, 1.0]))


def test_the_representation_is_chosen_by_name_and_checked_where_the_algorithm_is_built() -> None:
    with pytest.raises(
        ValueError, match=r"unknown representation 'tiles'; allowed: \['grid', 'tile_coding', 'tree_partition'\]"
    ):
        QLearning("MazeEnv-v0", policy_kwargs={"representation": "tiles"})
    with pytest.raises(ValueError, match=r"takes the policy_kwargs \['representation', 'representation_kwargs'\]"):
        QLearning("MazeEnv-v0", policy_kwargs={"net_arch": [64]})
    with pytest.raises(ValueError, match="the grid representation takes no representation_kwargs"):
        QLearning("MazeEnv-v0", policy_kwargs={"representation": "grid", "representation_kwargs": {"tilings": 2}})
    with pytest.raises(ValueError, match=r"DynaQ learns with the representations \['grid'\]"):
        DynaQ("MazeEnv-v0", policy_kwargs=TILES)


def test_initial_q_value_is_every_untouched_q_value() -> None:
    model = QLearning("MountainCarEnv-v0", policy_kwargs=TILES, initial_q_value=3.0)
    values = model.policy.action_values(np.array([[-0.5, 0.0], [0.3, 0.05]]), np.zeros(2, dtype=np.int64))
    assert values == pytest.approx(np.full((2, 3), 3.0))
    assert model.policy.q_table.shape == (4 * 7 * 7, 3)


TILE_ALGORITHMS = [QLearning, ERQLearning, ERTSQ, TreeDynaQ, PrioritizedERTSQ]


@pytest.mark.parametrize("cls", TILE_ALGORITHMS)
def test_every_tree_and_q_learning_algorithm_learns_with_tile_coding_and_saves_it(cls: type, tmp_path: Any) -> None:
    model = cls("MountainCarEnv-v0", seed=3, policy_kwargs=TILES, learning_rate=0.3)
    model.learn(1500)
    once = model.policy.q_table.copy()
    assert np.count_nonzero(once) > 4  # updates spread over several tiles
    split = cls("MountainCarEnv-v0", seed=3, policy_kwargs=TILES, learning_rate=0.3)
    split.learn(700)
    split.learn(800, reset_num_timesteps=False)
    assert np.array_equal(split.policy.q_table, once)  # learn(a) + learn(b) == learn(a + b)
    model.save(tmp_path / "model.zip")
    loaded = cls.load(tmp_path / "model.zip")
    assert loaded.policy_kwargs == TILES and np.array_equal(loaded.policy.q_table, once)
    points = np.random.default_rng(0).uniform([-1.2, -0.07], [0.6, 0.07], size=(50, 2))
    assert np.array_equal(loaded.predict(points, deterministic=True)[0], model.predict(points, deterministic=True)[0])
    # the greedy action is the argmax of the summed tiles
    expected = np.argmax(model.policy.action_values(points, np.zeros(50, dtype=np.int64)), axis=1)
    assert np.array_equal(model.predict(points, deterministic=True)[0], expected)


def test_experience_replay_replays_the_stored_states_through_the_tiles() -> None:
    model = ERQLearning("MountainCarEnv-v0", seed=2, policy_kwargs=TILES, buffer_size=50, planning_steps=3)
    model.learn(120)
    points = model.learner_state.view("table_points")
    table = model.experience_table
    assert points.shape == (50, 2, 2) and table.size == 50
    # each slot holds its experience's states, whose cells are the slot's cells
    slots = table.transitions
    assert np.array_equal(model.grid.cells(points[:, 0]), slots[:, 0]) and np.array_equal(
        model.grid.cells(points[:, 1]), slots[:, 2]
    )
    # the grid stores no states
    assert "table_points" not in dict(ERQLearning("MountainCarEnv-v0").learner_state.named_buffers())


def test_a_tile_coded_policy_reads_the_state_not_the_cell() -> None:
    model = QLearning("MountainCarEnv-v0", policy_kwargs=TILES)
    with pytest.raises(ValueError, match="reads Q at the state: the observation needs the key 'state'"):
        model.predict({"cell": np.array(3)})
    action, _ = model.predict({"state": np.array([-0.5, 0.0]), "cell": np.array(3)})
    assert action.shape == ()


@pytest.mark.parametrize("cls", [ERTSQ, TreeDynaQ])
def test_the_planner_process_plans_with_tile_coding_as_inline_does(cls: type) -> None:
    results = []
    for planner in ("inline", "lockstep"):
        with cls("MountainCarEnv-v0", seed=4, policy_kwargs=TILES, planning_steps=5, planner=planner) as model:
            model.learn(2000)
            results.append(model.policy.q_table.copy())
    assert np.array_equal(results[0], results[1])


def test_parameters_of_another_tile_coding_are_refused() -> None:
    model = QLearning("MountainCarEnv-v0", policy_kwargs=TILES)
    other = QLearning(
        "MountainCarEnv-v0", policy_kwargs={"representation": "tile_coding", "representation_kwargs": {"tilings": 2}}
    )
    with pytest.raises(DamagedModelFileError, match="q_table"):
        model.set_parameters(other.get_parameters())


def test_tile_coding_solves_mountain_car_where_the_grid_does_not_at_the_same_budget() -> None:
    """Sutton & Barto's setting (section 10.1: 8 tilings, ε = 0, Q starting at 0 under rewards of -1: optimism does
    the exploring): greedy episodes end at the goal; the grid's 10 x 10 cells under the same settings mostly do not."""
    warnings.filterwarnings("ignore", category=UserWarning)
    lengths = {}
    tiles = {"representation": "tile_coding", "representation_kwargs": {"tilings": 8}}
    for name, kwargs in {"tiles": tiles, "grid": None}.items():
        model = QLearning("MountainCar-v0", seed=7, policy_kwargs=kwargs, learning_rate=0.5, exploration_rate=0.0, gamma=1.0)
        model.learn(30_000)
        lengths[name] = np.mean([info["l"] for info in model.ep_info_buffer])
    assert lengths["tiles"] < 180 < lengths["grid"]


class _Recorder(gym.Wrapper):
    """Every transition the env gave: (i, a, r, i', terminated)."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.transitions: list[tuple[np.ndarray, int, float, np.ndarray, bool]] = []

    def reset(self, **kwargs: Any) -> Any:
        observation, info = self.env.reset(**kwargs)
        self.state = np.asarray(observation, dtype=np.float64)
        return observation, info

    def step(self, action: Any) -> Any:
        observation, reward, terminated, truncated, info = self.env.step(action)
        following = np.asarray(observation, dtype=np.float64)
        self.transitions.append((self.state, int(action), float(reward), following, bool(terminated)))
        self.state = following
        return observation, reward, terminated, truncated, info


def test_tile_coded_q_learning_is_the_semi_gradient_eq3_over_the_recorded_transitions() -> None:
    """QLearning on MountainCar-v0 with tiles: the weights after 20,000 steps are those of Sutton & Barto's
    semi-gradient Q-learning (eq. 9.7 with α = β / k) replayed in Python over the same transitions, to the bit; the
    goal's terminal transitions bootstrap from nothing (the goal's tiles are shared with states before it)."""
    env = _Recorder(gym.make("MountainCar-v0"))
    kwargs = {"tilings": 8, "tiles": 8}
    model = QLearning(env, seed=0, policy_kwargs={"representation": "tile_coding", "representation_kwargs": kwargs},
                      learning_rate=0.5, exploration_rate=0.0, gamma=1.0)  # fmt: skip
    model.learn(20_000)
    coding, beta, gamma = model.policy.q_representation, 0.5, 1.0
    assert sum(t[4] for t in env.transitions) >= 1  # the goal was reached: terminal transitions are among them
    w = np.zeros_like(model.q_table)

    def value(rows: np.ndarray, action: int) -> float:
        total = 0.0
        for row in rows:
            total += w[row, action]
        return total

    for state, action, reward, following, terminated in env.transitions:
        rows, next_rows = coding.rows(state[None])[0][0], coding.rows(following[None])[0][0]
        target = reward + (0.0 if terminated else gamma * max(value(next_rows, b) for b in range(3)))
        current = value(rows, action)
        share = beta * (target - current) / len(rows)
        for row in rows:
            w[row, action] += share
    assert np.array_equal(model.q_table, w)
