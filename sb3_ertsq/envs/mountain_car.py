"""The paper's mountain car (section 4.1, eq. 18): not gymnasium's ``MountainCar-v0``, which differs."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_ertsq.envs.actions import check_action
from sb3_ertsq.envs.dynamics import (
    MOUNTAIN_CAR_GOAL,
    MOUNTAIN_CAR_HIGH,
    MOUNTAIN_CAR_LOW,
    MOUNTAIN_CAR_START,
    mountain_car_step,
)
from sb3_ertsq.envs.rendering import Color, canvas, fill_disc, fill_rect

ENV_ID = "MountainCarEnv-v0"
# Truncation of the registered id (section 4: at most 2000 steps an episode).
MAX_EPISODE_STEPS = 2000

SKY_COLOR: Color = (255, 255, 255)
GROUND_COLOR: Color = (194, 178, 128)
TRACK_COLOR: Color = (0, 0, 0)
CAR_COLOR: Color = (40, 40, 200)
FLAG_COLOR: Color = (204, 204, 0)


class MountainCarEnv(gym.Env[np.ndarray, np.int64]):
    """
    ## Description

    The mountain car of Hwang et al., "An Experience Replay Method based on Tree Structure for Reinforcement
    Learning" (section 4.1): a car without enough power sits in a valley and must first back up the left slope
    to gather the energy to climb the right hill. Unlike gymnasium's ``MountainCar-v0`` it always starts at the
    bottom at rest, its position ends at the goal (0.5), it gives +1 on reaching the goal, and its episodes last
    up to 2000 steps.

    ## Observation Space

    The observation is a float64 `ndarray` with shape `(2,)`:

    | Num | Observation                          | Min   | Max  |
    |-----|--------------------------------------|-------|------|
    | 0   | position of the car along the x-axis | -1.2  | 0.5  |
    | 1   | velocity of the car                  | -0.07 | 0.07 |

    ## Action Space

    `Discrete(3)`; the action sets the throttle a of eq. 18:

    - 0: throttle reverse (a = -1)
    - 1: zero throttle (a = 0)
    - 2: throttle forward (a = +1)

    Any other value (a float, even `1.0`; a bool; `None`; an array that is not 0-d) raises `TypeError`,
    an integer outside [0, 3) raises `ValueError`.

    ## Transition Dynamics

    Eq. 18 of the paper:

    *v<sub>t+1</sub> = v<sub>t</sub> + 0.001 a<sub>t</sub> - 0.0025 cos(3 x<sub>t</sub>)*

    *x<sub>t+1</sub> = x<sub>t</sub> + v<sub>t+1</sub>*

    with the velocity clipped to `[-0.07, 0.07]` before the position update and the position clipped to
    `[-1.2, 0.5]`. The left wall is inelastic: reaching x = -1.2 with a negative velocity sets the velocity to 0.

    ## Reward

    -1 per step, and +1 (instead of -1) on the step that reaches the goal x >= 0.5.

    ## Starting State

    Always x = -0.5, v = 0 (the paper's initial position and velocity); no randomness.

    ## Episode End

    1. Termination: the position reaches the goal, x >= 0.5.
    2. Truncation: 2000 steps (`max_episode_steps=2000` of the registered `MountainCarEnv-v0`).

    ## Arguments

    ```python
    >>> import gymnasium as gym
    >>> import sb3_ertsq  # registers the ids
    >>> env = gym.make("MountainCarEnv-v0", render_mode="rgb_array")
    >>> env.reset(seed=0)
    (array([-0.5,  0. ]), {})

    ```

    `render_mode`: `None` or `"rgb_array"` (a 400 x 600 image drawn with numpy). `reset` takes no options.

    ## Version History

    * v0: the paper's version (eq. 18, start (-0.5, 0), rewards -1/+1, 2000 steps).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}
    observation_space: spaces.Box
    action_space: spaces.Discrete
    # The Q-grid the project uses for discrete(·) (docs/paper-notes.md: the paper does not state it).
    default_bins = (40, 40)

    def __init__(self, render_mode: str | None = None) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.render_mode = render_mode
        self.observation_space = spaces.Box(MOUNTAIN_CAR_LOW.copy(), MOUNTAIN_CAR_HIGH.copy(), dtype=np.float64)
        self.action_space = spaces.Discrete(3)
        self.state = MOUNTAIN_CAR_START.copy()

    def step(self, action: int | np.integer) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        reward, terminated = mountain_car_step(self.state, check_action(action, self.action_space))
        return self.state.copy(), reward, terminated, False, {}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if options:
            raise ValueError(f"MountainCarEnv.reset takes no options, got {options!r}")
        self.state = MOUNTAIN_CAR_START.copy()
        return self.state.copy(), {}

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn('render() needs render_mode="rgb_array" at construction')
            return None
        return render_mountain_car(float(self.state[0]))


def _height(x: np.ndarray | float) -> np.ndarray | float:
    # The drawn track only (gymnasium's picture of the valley); the dynamics are eq. 18.
    return np.sin(3.0 * x) * 0.45 + 0.55


def render_mountain_car(position: float, height: int = 400, width: int = 600) -> np.ndarray:
    """The valley, the goal flag and the car at ``position``, as an RGB array (height, width, 3)."""
    # The picture extends 0.1 past the goal so that the flag is visible.
    low, high = float(MOUNTAIN_CAR_LOW[0]), float(MOUNTAIN_CAR_HIGH[0]) + 0.1
    scale = width / (high - low)
    image = canvas(height, width, SKY_COLOR)
    # (width,): the row of the track surface in each column
    xs = low + (np.arange(width) + 0.5) / scale
    surface = height - np.asarray(_height(xs)) * scale
    rows = np.arange(height)[:, None] + 0.5
    image[rows >= surface[None, :]] = GROUND_COLOR
    image[np.abs(rows - surface[None, :]) <= 1.5] = TRACK_COLOR

    def column(x: float) -> float:
        return (x - low) * scale

    def row(x: float) -> float:
        return height - float(_height(x)) * scale

    flag_col, flag_row = column(MOUNTAIN_CAR_GOAL), row(MOUNTAIN_CAR_GOAL)
    fill_rect(image, flag_row - 50, flag_col - 1, flag_row, flag_col + 1, TRACK_COLOR)
    fill_rect(image, flag_row - 50, flag_col + 1, flag_row - 38, flag_col + 26, FLAG_COLOR)
    radius = 10.0
    fill_disc(image, row(position) - radius - 2, column(position), radius, CAR_COLOR)
    return image
