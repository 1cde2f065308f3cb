"""The paper's mobile robot in a maze (section 4.2), with a layout of our own (Fig. 10 is not in the text).

The layout is kept as module-level numpy arrays in :mod:`sb3_ertsq.envs.dynamics` (so the compiled kernels use
them) and re-exported here: ``MAZE_RECTANGLES`` (k, 4) as (x0, y0, x1, y1), ``MAZE_CIRCLES`` (1, 3) as
(cx, cy, r), ``MAZE_GOAL`` (x0, y0, x1, y1) and ``MAZE_STARTS`` (4, 2). See docs/environments.md for a picture.
"""

from __future__ import annotations

import functools
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_ertsq.envs.actions import check_action
from sb3_ertsq.envs.dynamics import (
    MAZE_CIRCLES,
    MAZE_GOAL,
    MAZE_HIGH,
    MAZE_LOW,
    MAZE_MOVE,
    MAZE_RECTANGLES,
    MAZE_SIZE,
    MAZE_STARTS,
    maze_blocked,
    maze_step,
)
from sb3_ertsq.envs.rendering import Color, canvas, fill_disc, fill_rect

__all__ = [
    "ENV_ID",
    "MAX_EPISODE_STEPS",
    "MAZE_CIRCLES",
    "MAZE_GOAL",
    "MAZE_MOVE",
    "MAZE_RECTANGLES",
    "MAZE_SIZE",
    "MAZE_STARTS",
    "MazeEnv",
    "maze_blocked",
    "render_maze",
]

ENV_ID = "MazeEnv-v0"
# Truncation of the registered id (section 4: at most 5000 steps an episode).
MAX_EPISODE_STEPS = 5000

FLOOR_COLOR: Color = (255, 255, 255)
WALL_COLOR: Color = (40, 40, 40)
BLOCK_COLOR: Color = (90, 90, 120)
CIRCLE_COLOR: Color = (0, 0, 0)
GOAL_COLOR: Color = (60, 180, 75)
START_COLOR: Color = (205, 225, 255)
AGENT_COLOR: Color = (220, 30, 30)
# Pixels per maze unit and wall thickness in pixels of the rendering.
RENDER_SCALE = 2
RENDER_WALL = 8


class MazeEnv(gym.Env[np.ndarray, np.int64]):
    """
    ## Description

    The mobile robot in a maze of Hwang et al., "An Experience Replay Method based on Tree Structure for
    Reinforcement Learning" (section 4.2): a robot in a walled 300 x 300 square starts in one of the four corners
    and must reach the goal rectangle in the centre, around five U-shaped blocks and one solid circle. The paper's
    Fig. 10 is not available, so the layout is ours (docs/environments.md): the goal sits in a U open towards the
    top, the circle stands in front of that opening, and each quadrant holds a U open towards the side wall.

    ## Observation Space

    The observation is a float64 `ndarray` with shape `(2,)`:

    | Num | Observation        | Min | Max |
    |-----|--------------------|-----|-----|
    | 0   | x (left to right)  | 0   | 300 |
    | 1   | y (bottom to top)  | 0   | 300 |

    Every position the robot can reach is 2.5 + 5k in both coordinates: the centre of a cell of the 60 x 60 grid.

    ## Action Space

    `Discrete(4)`, each a move of 5.0: 0 up (+y), 1 down (-y), 2 left (-x), 3 right (+x).
    Any other value (a float, even `1.0`; a bool; `None`; an array that is not 0-d) raises `TypeError`,
    an integer outside [0, 4) raises `ValueError`.

    ## Transition Dynamics

    The robot moves by 5.0 in the chosen direction unless the move is blocked: a move is blocked when it would end
    outside the walls or when its straight segment enters the interior of an obstacle; a blocked move leaves the
    position unchanged. Obstacles are at least 10 units thick and their edges lie on cell boundaries.

    ## Reward

    +100 for a move that ends inside the goal rectangle, -100 for a blocked move (wall or obstacle), -0.00001
    otherwise.

    ## Starting State

    One of the four corner cell centres (2.5, 2.5), (297.5, 2.5), (2.5, 297.5), (297.5, 297.5), drawn uniformly
    from `np_random` at each reset; `reset(options={"corner": k})` picks corner k (0..3, in that order) instead.

    ## Episode End

    1. Termination: the robot reaches the goal.
    2. Truncation: 5000 steps (`max_episode_steps=5000` of the registered `MazeEnv-v0`).

    ## Arguments

    ```python
    >>> import gymnasium as gym
    >>> import sb3_ertsq  # registers the ids
    >>> env = gym.make("MazeEnv-v0", render_mode="rgb_array")
    >>> env.reset(seed=0, options={"corner": 3})
    (array([297.5, 297.5]), {})

    ```

    `render_mode`: `None` or `"rgb_array"` (a 616 x 616 image drawn with numpy: 2 pixels a unit, 8-pixel walls).

    ## Version History

    * v0: the paper's rules (section 4.2) on the layout of docs/environments.md.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}
    observation_space: spaces.Box
    action_space: spaces.Discrete
    # The Q-grid the project uses for discrete(·): 5-unit cells, one per reachable position.
    default_bins = (60, 60)

    def __init__(self, render_mode: str | None = None) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.render_mode = render_mode
        self.observation_space = spaces.Box(MAZE_LOW.copy(), MAZE_HIGH.copy(), dtype=np.float64)
        self.action_space = spaces.Discrete(4)
        self.state = MAZE_STARTS[0].copy()

    def step(self, action: int | np.integer) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        reward, terminated = maze_step(self.state, check_action(action, self.action_space))
        return self.state.copy(), reward, terminated, False, {}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        corner = start_corner(options)
        if corner is None:
            corner = int(self.np_random.integers(len(MAZE_STARTS)))
        self.state = MAZE_STARTS[corner].copy()
        return self.state.copy(), {}

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn('render() needs render_mode="rgb_array" at construction')
            return None
        return render_maze(self.state)


def start_corner(options: dict[str, Any] | None) -> int | None:
    """The corner asked for by reset ``options`` (``{"corner": k}``), or None to draw one."""
    if not options:
        return None
    unknown = set(options) - {"corner"}
    if unknown:
        raise ValueError(f"unknown MazeEnv reset options {sorted(unknown)}; the only option is 'corner'")
    corner = options["corner"]
    if corner is None:
        return None
    if not isinstance(corner, (int, np.integer)) or isinstance(corner, bool) or not 0 <= corner < len(MAZE_STARTS):
        raise ValueError(f"reset option corner must be an int in [0, {len(MAZE_STARTS)}) or None, got {corner!r}")
    return int(corner)


def pixel(x: float, y: float) -> tuple[float, float]:
    """(row, col) of the maze point (x, y) in the rendering (y grows upwards, rows downwards)."""
    return RENDER_WALL + (MAZE_SIZE - y) * RENDER_SCALE, RENDER_WALL + x * RENDER_SCALE


def _fill_box(image: np.ndarray, x0: float, y0: float, x1: float, y1: float, color: Color) -> None:
    top, left = pixel(x0, y1)
    bottom, right = pixel(x1, y0)
    fill_rect(image, top, left, bottom, right, color)


@functools.lru_cache(maxsize=1)
def _background() -> np.ndarray:
    size = int(MAZE_SIZE * RENDER_SCALE) + 2 * RENDER_WALL
    image = canvas(size, size, WALL_COLOR)
    _fill_box(image, 0.0, 0.0, MAZE_SIZE, MAZE_SIZE, FLOOR_COLOR)
    half = MAZE_MOVE / 2
    for x, y in MAZE_STARTS:
        _fill_box(image, x - half, y - half, x + half, y + half, START_COLOR)
    _fill_box(image, MAZE_GOAL[0], MAZE_GOAL[1], MAZE_GOAL[2], MAZE_GOAL[3], GOAL_COLOR)
    for x0, y0, x1, y1 in MAZE_RECTANGLES:
        _fill_box(image, x0, y0, x1, y1, BLOCK_COLOR)
    for cx, cy, radius in MAZE_CIRCLES:
        fill_disc(image, *pixel(cx, cy), radius * RENDER_SCALE, CIRCLE_COLOR)
    image.flags.writeable = False
    return image


def render_maze(position: np.ndarray | None = None) -> np.ndarray:
    """Walls, obstacles, goal, start cells and (unless None) the robot at ``position``, as an RGB array."""
    image = _background().copy()
    if position is not None:
        fill_disc(image, *pixel(float(position[0]), float(position[1])), MAZE_MOVE / 2 * RENDER_SCALE, AGENT_COLOR)
    return image
