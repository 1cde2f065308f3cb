"""The paper's two environments as single gymnasium envs: dynamics, rewards, episode ends, errors, rendering."""

from __future__ import annotations

import math
import warnings
from collections import deque

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from hypothesis import given, settings
from hypothesis import strategies as st
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from sb3_ertsq.envs import MazeEnv, MountainCarEnv, register_envs
from sb3_ertsq.envs import maze as maze_module
from sb3_ertsq.envs import mountain_car as mountain_car_module
from sb3_ertsq.envs.dynamics import maze_blocked
from sb3_ertsq.envs.maze import MAZE_CIRCLES, MAZE_GOAL, MAZE_RECTANGLES, MAZE_STARTS, pixel

register_envs()

CORNERS = {tuple(corner) for corner in MAZE_STARTS.tolist()}


def eq18(x: float, v: float, action: int) -> tuple[float, float]:
    """Eq. 18 written out in plain Python, with the clipping and the inelastic left wall."""
    v = v + 0.001 * (action - 1) - 0.0025 * math.cos(3 * x)
    v = min(max(v, -0.07), 0.07)
    x = min(max(x + v, -1.2), 0.5)
    if x == -1.2 and v < 0:
        v = 0.0
    return x, v


def maze_env_at(x: float, y: float) -> MazeEnv:
    env = MazeEnv()
    env.reset(seed=0)
    env.state = np.array([x, y])
    return env


# ---- mountain car -------------------------------------------------------------------------------------------
@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(0, 2), min_size=1, max_size=400))
def test_mountain_car_follows_eq18(actions: list[int]) -> None:
    """Every step equals eq. 18 computed by hand, bit for bit, with reward -1 (or +1 at the goal)."""
    env = MountainCarEnv()
    obs, _ = env.reset(seed=0)
    x, v = -0.5, 0.0
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(action)
        x, v = eq18(x, v, action)
        assert obs.tolist() == [x, v]
        assert obs.dtype == np.float64
        assert terminated == (x >= 0.5) and not truncated and info == {}
        assert reward == (1.0 if terminated else -1.0)
        if terminated:
            break


def test_mountain_car_reaches_goal_with_bang_bang() -> None:
    """Pushing along the velocity reaches x = 0.5: the last step gives +1 and terminates, all others -1."""
    env = MountainCarEnv()
    obs, _ = env.reset(seed=1)
    rewards = []
    for _ in range(2000):
        obs, reward, terminated, _, _ = env.step(2 if obs[1] >= 0 else 0)
        rewards.append(reward)
        if terminated:
            break
    assert terminated and obs[0] == 0.5
    assert rewards[-1] == 1.0 and set(rewards[:-1]) == {-1.0}


def test_mountain_car_left_wall_is_inelastic() -> None:
    """Reaching x = -1.2 with a negative velocity stops the car there."""
    env = MountainCarEnv()
    env.reset()
    env.state = np.array([-1.19, -0.05])
    obs, reward, terminated, _, _ = env.step(0)
    assert obs.tolist() == [-1.2, 0.0] and reward == -1.0 and not terminated


def test_mountain_car_starts_at_rest_at_minus_half() -> None:
    """Every reset, whatever the seed, starts at exactly (-0.5, 0)."""
    env = MountainCarEnv()
    for seed in (None, 0, 1, 12345):
        obs, info = env.reset(seed=seed)
        assert obs.tolist() == [-0.5, 0.0] and info == {}
        env.step(2)
    with pytest.raises(ValueError, match="no options"):
        env.reset(options={"low": -0.6})


# ---- maze ---------------------------------------------------------------------------------------------------
def test_maze_starts_in_all_four_corners_and_only_there() -> None:
    """Resets draw the four corner cell centres, each of them, nothing else."""
    env = MazeEnv()
    env.reset(seed=3)
    starts = {tuple(env.reset()[0].tolist()) for _ in range(200)}
    assert starts == CORNERS == {(2.5, 2.5), (297.5, 2.5), (2.5, 297.5), (297.5, 297.5)}


def test_maze_corner_option_and_seeding() -> None:
    """options={"corner": k} starts at corner k; equal seeds give equal corner sequences; bad options are refused."""
    env = MazeEnv()
    for k in range(4):
        assert env.reset(options={"corner": k})[0].tolist() == MAZE_STARTS[k].tolist()
    sequences = []
    for _ in range(2):
        env.reset(seed=11)
        sequences.append([tuple(env.reset()[0]) for _ in range(30)])
    assert sequences[0] == sequences[1]
    for bad in ({"corner": 4}, {"corner": 1.0}, {"corner": True}, {"start": 0}):
        with pytest.raises(ValueError, match="corner"):
            env.reset(options=bad)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 3), st.lists(st.integers(0, 3), min_size=1, max_size=300))
def test_maze_positions_stay_on_free_cell_centres(corner: int, actions: list[int]) -> None:
    """Every position is a free 60 x 60 cell centre; a move is either 5 units with -1e-5/+100 or none with -100."""
    env = MazeEnv()
    obs, _ = env.reset(options={"corner": corner})
    for action in actions:
        before = obs
        obs, reward, terminated, _, _ = env.step(action)
        assert np.all((obs - 2.5) % 5.0 == 0.0) and np.all((obs > 0) & (obs < 300))
        moved = float(np.abs(obs - before).sum())
        assert (moved, reward) in {(5.0, -0.00001), (5.0, 100.0), (0.0, -100.0)}
        assert terminated == (reward == 100.0)
        if terminated:
            break


def test_maze_wall_collision_leaves_position_with_minus_100() -> None:
    """Moving into the outer wall from a corner keeps the position and gives -100."""
    env = maze_env_at(2.5, 2.5)
    for action in (1, 2):  # down, left
        obs, reward, terminated, _, _ = env.step(action)
        assert obs.tolist() == [2.5, 2.5] and reward == -100.0 and not terminated
    env = maze_env_at(297.5, 297.5)
    for action in (0, 3):  # up, right
        obs, reward, _, _, _ = env.step(action)
        assert obs.tolist() == [297.5, 297.5] and reward == -100.0


@pytest.mark.parametrize(
    ("x", "y", "action"),
    [
        (77.5, 62.5, 3),  # into the lower-left U's base from inside its cup
        (152.5, 102.5, 0),  # into the base of the goal's U from below
        (152.5, 217.5, 0),  # into the circle from below
        (127.5, 237.5, 3),  # into the circle from the left
    ],
)
def test_maze_obstacle_collision_leaves_position_with_minus_100(x: float, y: float, action: int) -> None:
    """A move into a U block or the circle keeps the position and gives -100."""
    env = maze_env_at(x, y)
    obs, reward, terminated, _, _ = env.step(action)
    assert obs.tolist() == [x, y] and reward == -100.0 and not terminated


def test_maze_collision_rule_tests_the_whole_segment() -> None:
    """A move is blocked when its segment enters an obstacle even if both end points are outside it."""
    # Through a whole 10-unit-thick block (the lower-left U's base, x in [80, 90]).
    assert maze_blocked(75.0, 60.0, 95.0, 60.0) and not maze_blocked(75.0, 60.0, 79.0, 60.0)
    # A chord of the circle (centre (150, 240), r = 20) between two points outside it.
    assert math.hypot(130.5 - 150.0, 235.0 - 240.0) > 20.0
    assert maze_blocked(130.5, 235.0, 130.5, 245.0) and not maze_blocked(129.5, 235.0, 129.5, 245.0)
    # Touching an obstacle's edge is not entering it; leaving the square is blocked.
    assert not maze_blocked(75.0, 60.0, 80.0, 60.0)
    assert maze_blocked(2.5, 2.5, 2.5, -2.5) and maze_blocked(297.5, 2.5, 302.5, 2.5)


def test_maze_segment_rule_equals_end_point_rule_on_the_lattice() -> None:
    """From every cell centre, a move is blocked exactly when its end point is outside the square or in an obstacle."""

    def inside_obstacle(x: float, y: float) -> bool:
        in_rectangle = any(x0 < x < x1 and y0 < y < y1 for x0, y0, x1, y1 in MAZE_RECTANGLES)
        return in_rectangle or any(math.hypot(x - cx, y - cy) < r for cx, cy, r in MAZE_CIRCLES)

    centres = np.arange(2.5, 300.0, 5.0)
    for x in centres:
        for y in centres:
            for dx, dy in ((0.0, 5.0), (0.0, -5.0), (-5.0, 0.0), (5.0, 0.0)):
                x1, y1 = x + dx, y + dy
                end_point_rule = not (0 <= x1 <= 300 and 0 <= y1 <= 300) or inside_obstacle(x1, y1)
                assert maze_blocked(x, y, x1, y1) == (end_point_rule or inside_obstacle(x, y))


def test_maze_goal_gives_100_and_terminates() -> None:
    """A move ending inside the goal rectangle gives +100 and terminates; a free move gives -0.00001."""
    env = maze_env_at(152.5, 172.5)
    obs, reward, terminated, _, _ = env.step(1)
    assert obs.tolist() == [152.5, 167.5] and reward == -0.00001 and not terminated
    obs, reward, terminated, truncated, _ = env.step(1)
    assert obs.tolist() == [152.5, 162.5] and reward == 100.0 and terminated and not truncated


def test_maze_layout_is_well_formed() -> None:
    """Obstacles are >= 10 units thick on cell boundaries, inside the square, clear of the goal and the starts."""
    assert MAZE_RECTANGLES.shape[1] == 4 and MAZE_CIRCLES.shape == (1, 3)
    for x0, y0, x1, y1 in MAZE_RECTANGLES:
        assert x1 - x0 >= 10 and y1 - y0 >= 10
        assert all(value % 5 == 0 and 0 <= value <= 300 for value in (x0, y0, x1, y1))
        gx0, gy0, gx1, gy1 = MAZE_GOAL
        assert x1 <= gx0 or x0 >= gx1 or y1 <= gy0 or y0 >= gy1
    assert 2 * MAZE_CIRCLES[0, 2] >= 10
    assert all(value % 5 == 0 for value in MAZE_GOAL)
    for x, y in MAZE_STARTS:
        assert not maze_blocked(x, y, x, y)


def test_maze_goal_reachable_from_every_corner() -> None:
    """A breadth-first search over the env's own moves reaches the goal from each corner (73 or 54 moves)."""
    lengths = []
    for corner in range(4):
        env = MazeEnv()
        start = tuple(env.reset(options={"corner": corner})[0].tolist())
        distance = {start: 0}
        queue = deque([start])
        found = None
        while queue and found is None:
            here = queue.popleft()
            for action in range(4):
                env.state = np.array(here)
                obs, _, terminated, _, _ = env.step(action)
                there = tuple(obs.tolist())
                if terminated:
                    found = distance[here] + 1
                    break
                if there not in distance:
                    distance[there] = distance[here] + 1
                    queue.append(there)
        lengths.append(found)
    assert lengths == [73, 73, 54, 54]


# ---- both ---------------------------------------------------------------------------------------------------
ENV_CLASSES = [MountainCarEnv, MazeEnv]
ENV_IDS = [mountain_car_module.ENV_ID, maze_module.ENV_ID]


@pytest.mark.parametrize(("env_id", "steps", "action"), [("MountainCarEnv-v0", 2000, 1), ("MazeEnv-v0", 5000, 1)])
def test_registered_ids_truncate_at_the_paper_limits(env_id: str, steps: int, action: int) -> None:
    """gym.make truncates after 2000 (mountain car) / 5000 (maze) steps that never reach the goal."""
    env = gym.make(env_id)
    assert env.spec is not None and env.spec.max_episode_steps == steps
    env.reset(seed=0)
    for t in range(1, steps + 1):
        _, _, terminated, truncated, _ = env.step(action)
        assert not terminated and truncated == (t == steps)


def test_register_envs_is_idempotent() -> None:
    """Registering again changes nothing and warns about nothing."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        register_envs()
        register_envs()
    assert gym.spec("MountainCarEnv-v0").entry_point == "sb3_ertsq.envs.mountain_car:MountainCarEnv"
    assert gym.spec("MazeEnv-v0").entry_point == "sb3_ertsq.envs.maze:MazeEnv"


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_env_checkers_pass_without_warnings(env_id: str) -> None:
    """gymnasium's and SB3's env checkers pass, render checks included, with every warning an error."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(gym.make(env_id).unwrapped)
        gym_check_env(gym.make(env_id, render_mode="rgb_array").unwrapped)
        sb3_check_env(gym.make(env_id).unwrapped)
        sb3_check_env(gym.make(env_id, render_mode="rgb_array").unwrapped, skip_render_check=False)


BAD_ACTIONS = [
    (1.0, TypeError),
    (np.float64(1.0), TypeError),
    (float("nan"), TypeError),
    ("1", TypeError),
    (None, TypeError),
    (True, TypeError),
    (np.array([1]), TypeError),
    (np.array([[1]]), TypeError),
    (np.array(1.0), TypeError),
    (-1, ValueError),
    (np.int64(-1), ValueError),
    (np.array(7), ValueError),
]


@pytest.mark.parametrize("env_class", ENV_CLASSES)
@pytest.mark.parametrize(("action", "error"), BAD_ACTIONS)
def test_bad_actions_are_rejected_naming_action_and_space(
    env_class: type[gym.Env], action: object, error: type[Exception]
) -> None:
    """A bad action raises TypeError/ValueError whose message names the action and the action space."""
    env = env_class()
    env.reset(seed=0)
    with pytest.raises(error) as raised:
        env.step(action)
    assert repr(action) in str(raised.value) and str(env.action_space) in str(raised.value)


@pytest.mark.parametrize("env_class", ENV_CLASSES)
def test_out_of_range_action_is_rejected(env_class: type[gym.Env]) -> None:
    """The first integer past the space raises ValueError naming it."""
    env = env_class()
    env.reset(seed=0)
    n = int(env.action_space.n)
    with pytest.raises(ValueError, match=rf"invalid action {n} for action space Discrete\({n}\)"):
        env.step(n)


@pytest.mark.parametrize("env_class", ENV_CLASSES)
@pytest.mark.parametrize("action", [1, np.int64(1), np.int32(1), np.uint8(1), np.array(1), np.array(1, dtype=np.int16)])
def test_integer_like_actions_are_accepted(env_class: type[gym.Env], action: object) -> None:
    """Python ints, numpy integer scalars and 0-d integer arrays are valid actions."""
    env = env_class()
    env.reset(seed=0)
    reference = env_class()
    reference.reset(seed=0)
    assert env.step(action)[0].tolist() == reference.step(1)[0].tolist()


def test_maze_rendering_draws_walls_obstacles_goal_and_agent() -> None:
    """The maze image is uint8 (616, 616, 3) with wall, block, circle, goal and agent colours where they belong."""
    env = MazeEnv(render_mode="rgb_array")
    env.reset(options={"corner": 0})
    image = env.render()
    assert image is not None and image.shape == (616, 616, 3) and image.dtype == np.uint8

    def at(x: float, y: float, image: np.ndarray = image) -> tuple[int, ...]:
        row, col = pixel(x, y)
        return tuple(image[int(row), int(col)].tolist())

    assert tuple(image[0, 0].tolist()) == maze_module.WALL_COLOR == tuple(image[-1, 300].tolist())
    assert at(150.0, 150.0) == maze_module.GOAL_COLOR
    assert at(85.0, 60.0) == maze_module.BLOCK_COLOR
    assert at(150.0, 240.0) == maze_module.CIRCLE_COLOR
    assert at(2.5, 2.5) == maze_module.AGENT_COLOR
    assert at(50.0, 150.0) == maze_module.FLOOR_COLOR
    env.step(0)
    moved = env.render()
    assert at(2.5, 7.5, moved) == maze_module.AGENT_COLOR and at(2.5, 2.5, moved) != maze_module.AGENT_COLOR


def test_mountain_car_rendering_draws_track_flag_and_car() -> None:
    """The mountain-car image is uint8 (400, 600, 3) with ground, flag and a car that moves with the position."""
    env = MountainCarEnv(render_mode="rgb_array")
    env.reset()
    image = env.render()
    assert image is not None and image.shape == (400, 600, 3) and image.dtype == np.uint8
    colours = {tuple(c) for c in image.reshape(-1, 3).tolist()}
    for colour in (mountain_car_module.GROUND_COLOR, mountain_car_module.FLAG_COLOR, mountain_car_module.CAR_COLOR):
        assert colour in colours
    car_columns = np.flatnonzero((image == mountain_car_module.CAR_COLOR).all(axis=2).any(axis=0))
    assert abs(car_columns.mean() - (-0.5 + 1.2) / 1.8 * 600) < 2
    env.state = np.array([0.3, 0.0])
    moved = np.flatnonzero((env.render() == mountain_car_module.CAR_COLOR).all(axis=2).any(axis=0))
    assert abs(moved.mean() - (0.3 + 1.2) / 1.8 * 600) < 2


@pytest.mark.parametrize("env_class", ENV_CLASSES)
def test_render_without_mode_warns_and_returns_none(env_class: type[gym.Env]) -> None:
    """render() without render_mode returns None with a warning; an unknown render_mode is refused."""
    env = env_class()
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None
    with pytest.raises(ValueError, match="render_mode"):
        env_class(render_mode="human")
