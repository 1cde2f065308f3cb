"""discrete(·): the uniform grid, the gymnasium wrapper, and the VecEnv adapters around them."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers import DiscretizeObservation as GymnasiumDiscretize
from hypothesis import given, settings
from hypothesis import strategies as st
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

from sb3_ertsq.representation.discretize import CELL_KEY, STATE_KEY, DiscretizeObservation
from sb3_ertsq.representation.uniform_grid import UniformGrid, grid_for_space
from sb3_ertsq.vec_env.env_util import make_discretized_vec_env
from sb3_ertsq.vec_env.transitions import VecEnvTransitions
from sb3_ertsq.vec_env.vec_discretize import VecDiscretizeObservation


@st.composite
def grids_and_points(draw):
    """A random grid (1-4 dims) and points inside its bounds."""
    n_dims = draw(st.integers(1, 4))
    bins = [draw(st.integers(1, 12)) for _ in range(n_dims)]
    low = np.array([draw(st.floats(-100, 100)) for _ in range(n_dims)])
    width = np.array([draw(st.floats(1e-3, 100)) for _ in range(n_dims)])
    grid = UniformGrid(bins, low, low + width)
    fractions = np.array(draw(st.lists(st.lists(st.floats(0, 1), min_size=n_dims, max_size=n_dims), min_size=1, max_size=20)))
    return grid, grid.low + fractions * (grid.high - grid.low)


@settings(max_examples=200, deadline=None)
@given(grids_and_points())
def test_every_point_lands_in_exactly_one_cell_that_contains_it(case):
    """Each in-bounds point maps to one cell index in range whose box contains it."""
    grid, points = case
    cells = grid.cells(points)
    assert np.all((cells >= 0) & (cells < grid.n_cells))
    for point, cell in zip(points, cells, strict=True):
        lower, upper = grid.cell_bounds(int(cell))
        # boxes are [lower, upper) except the last cell per dimension, which is closed; allow float rounding
        tolerance = 1e-9 * (grid.high - grid.low)
        assert np.all(point >= lower - tolerance)
        assert np.all(point <= upper + tolerance)
        assert grid.cell(point) == cell


@settings(max_examples=100, deadline=None)
@given(grids_and_points(), st.floats(1.0, 1e6))
def test_points_outside_are_clipped_to_the_edge_cells(case, distance):
    """A point beyond the bounds maps to the cell of the nearest in-bounds point on the edge."""
    grid, points = case
    for point in points:
        for d in range(grid.n_dims):
            above, below = point.copy(), point.copy()
            above[d] = grid.high[d] + distance
            below[d] = grid.low[d] - distance
            edge_high, edge_low = point.copy(), point.copy()
            edge_high[d] = grid.high[d]
            edge_low[d] = grid.low[d]
            assert grid.cell(above) == grid.cell(edge_high)
            assert grid.cell(below) == grid.cell(edge_low)


@settings(max_examples=100, deadline=None)
@given(grids_and_points())
def test_numbering_matches_gymnasium(case):
    """Cell indices follow gymnasium's DiscretizeObservation numbering (row-major, first dimension most significant)."""
    grid, points = case
    space = gym.spaces.Box(grid.low, grid.high, dtype=np.float64)
    env = gym.make("MountainCar-v0")
    env.observation_space = space  # only the space is read by the wrapper's observation()
    reference = GymnasiumDiscretize(env, bins=tuple(int(b) for b in grid.bins))
    for point in points:
        # gymnasium nudges the upper edge down by 1e-8; compare away from the cell edges
        offsets = (point - grid.low) / grid.cell_width
        if np.any(np.abs(offsets - np.round(offsets)) < 1e-6):
            continue
        assert reference.observation(point) == grid.cell(point)


def test_bad_grids_are_refused():
    """Infinite bounds name the dimension; non-Box spaces raise TypeError; bad bins raise clear errors."""
    infinite = gym.spaces.Box(np.array([0.0, -np.inf]), np.array([1.0, np.inf]), dtype=np.float64)
    with pytest.raises(ValueError, match="dimension 1 has infinite bounds"):
        grid_for_space(infinite, 4)
    assert grid_for_space(infinite, 4, bounds=([0.0, -5.0], [1.0, 5.0])).n_cells == 16
    with pytest.raises(TypeError, match="Box"):
        grid_for_space(gym.spaces.Discrete(3), 4)
    with pytest.raises(TypeError, match="Box"):
        DiscretizeObservation(gym.make("FrozenLake-v1"))
    with pytest.raises(ValueError, match=r"in \[1, "):
        UniformGrid([0, 3], [0, 0], [1, 1])
    with pytest.raises(ValueError, match="2 dimensions"):
        UniformGrid([3, 3, 3], [0, 0], [1, 1])
    with pytest.raises(TypeError, match="ints"):
        UniformGrid([3.5, 3], [0, 0], [1, 1])
    with pytest.raises(ValueError, match="greater than low"):
        UniformGrid(3, [1.0], [1.0])


def test_wrapper_gives_state_and_cell_and_pickles():
    """The wrapper's observation holds i_t and discrete(i_t), and it survives pickling (SubprocVecEnv workers)."""
    env = DiscretizeObservation(gym.make("MountainCar-v0"), bins=(8, 6))
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert obs[CELL_KEY] == env.grid.cell(obs[STATE_KEY])
    clone = pickle.loads(pickle.dumps(env))
    assert clone.grid.same_as(env.grid)


def test_terminal_observations_carry_both_forms():
    """Through DummyVecEnv and SubprocVecEnv workers, terminal observations hold state and cell, and the adapter reads them."""
    for vec_env_cls in (DummyVecEnv, SubprocVecEnv):
        venv = make_vec_env(
            "CartPole-v1",
            n_envs=2,
            seed=0,
            vec_env_cls=vec_env_cls,
            wrapper_class=DiscretizeObservation,
            wrapper_kwargs={"bins": 5, "bounds": ([-2.4, -3, -0.21, -3.5], [2.4, 3, 0.21, 3.5])},
        )
        try:
            source = VecEnvTransitions(venv)
            venv.reset()
            ended = 0
            for _ in range(200):
                n_done = source.step_transitions(np.zeros(2, dtype=np.int64))
                for k in np.flatnonzero(source.dones):
                    ended += 1
                    terminal = source.infos[k]["terminal_observation"]
                    assert np.array_equal(source.next_state[k], terminal[STATE_KEY])
                    assert source.next_cell[k] == terminal[CELL_KEY]
                    assert source.terminated[k]  # always pushing left ends by termination, not truncation
                assert n_done == int(source.dones.sum())
            assert ended > 0
        finally:
            venv.close()


def test_box_vec_env_is_discretized_in_process():
    """A Box-observation VecEnv is wrapped in VecDiscretizeObservation, terminal observations included."""
    venv, grid = make_discretized_vec_env(make_vec_env("MountainCar-v0", n_envs=2, seed=0), bins=7)
    assert isinstance(venv, VecDiscretizeObservation)
    obs = venv.reset()
    assert np.array_equal(obs[CELL_KEY], grid.cells(obs[STATE_KEY]))
    venv.close()


def test_discretized_vec_env_grid_must_match():
    """A VecEnv already discretized with another grid than the model's is refused."""
    venv = make_vec_env("MountainCar-v0", wrapper_class=DiscretizeObservation, wrapper_kwargs={"bins": 5})
    same, grid = make_discretized_vec_env(venv)
    assert same is venv and list(grid.bins) == [5, 5]
    with pytest.raises(ValueError, match="discretizes with"):
        make_discretized_vec_env(venv, bins=6)
