"""The compiled per-step dynamics of the paper's two environments (section 4), shared by the gymnasium envs and the
native VecEnv (:mod:`sb3_ertsq.vec_env.native_kernels`) so that both give identical trajectories.

``MOUNTAIN_CAR`` and ``MAZE`` name the two envs for :func:`start_episode`, which puts a state where an episode starts.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from sb3_ertsq.core.rng import randint

MOUNTAIN_CAR = 0
MAZE = 1

# ---- Mountain car, section 4.1 -------------------------------------------------------------------------------
MOUNTAIN_CAR_LOW = np.array([-1.2, -0.07])
MOUNTAIN_CAR_HIGH = np.array([0.5, 0.07])
MOUNTAIN_CAR_START = np.array([-0.5, 0.0])
MOUNTAIN_CAR_FORCE = 0.001
MOUNTAIN_CAR_GRAVITY = 0.0025
MOUNTAIN_CAR_GOAL = 0.5


@nb.njit(cache=True, error_model="numpy")
def mountain_car_step(state: np.ndarray, action: int) -> tuple[float, bool]:
    """One step of eq. 18 on ``state = (x, v)`` in place; returns ``(reward, terminated)``."""
    x = state[0]
    # eq. 18: a in {-1, 0, +1} for actions 0, 1, 2
    v = state[1] + MOUNTAIN_CAR_FORCE * (action - 1) - MOUNTAIN_CAR_GRAVITY * math.cos(3.0 * x)
    v = min(max(v, MOUNTAIN_CAR_LOW[1]), MOUNTAIN_CAR_HIGH[1])
    x = min(max(x + v, MOUNTAIN_CAR_LOW[0]), MOUNTAIN_CAR_HIGH[0])
    # The usual inelastic left wall (the paper leaves it unstated).
    if x == MOUNTAIN_CAR_LOW[0] and v < 0.0:
        v = 0.0
    state[0] = x
    state[1] = v
    # Section 4.1: +1 on touching the goal, -1 otherwise.
    if x >= MOUNTAIN_CAR_GOAL:
        return 1.0, True
    return -1.0, False


# ---- Maze, section 4.2 (the layout is ours: Fig. 10 is not in the text; see docs/environments.md) -------------
MAZE_SIZE = 300.0
MAZE_MOVE = 5.0
MAZE_LOW = np.array([0.0, 0.0])
MAZE_HIGH = np.array([MAZE_SIZE, MAZE_SIZE])
# Corner cell centres of the 60 x 60 grid: every reachable position is then a cell centre.
MAZE_STARTS = np.array([[2.5, 2.5], [297.5, 2.5], [2.5, 297.5], [297.5, 297.5]])
# Actions 0..3: up, down, left, right (y grows upwards).
MAZE_MOVES = np.array([[0.0, MAZE_MOVE], [0.0, -MAZE_MOVE], [-MAZE_MOVE, 0.0], [MAZE_MOVE, 0.0]])
# Goal rectangle (x0, y0, x1, y1) in the centre.
MAZE_GOAL = np.array([135.0, 135.0, 165.0, 165.0])
# U-shaped blocks as rectangles (x0, y0, x1, y1), 10 units thick, edges on multiples of 5 (cell boundaries).
MAZE_RECTANGLES = np.array(
    [
        # the U around the goal, open towards the top
        [105.0, 105.0, 195.0, 115.0],
        [105.0, 115.0, 115.0, 195.0],
        [185.0, 115.0, 195.0, 195.0],
        # lower-left U, open towards the left wall
        [80.0, 30.0, 90.0, 90.0],
        [30.0, 30.0, 80.0, 40.0],
        [30.0, 80.0, 80.0, 90.0],
        # lower-right U, open towards the right wall
        [210.0, 30.0, 220.0, 90.0],
        [220.0, 30.0, 270.0, 40.0],
        [220.0, 80.0, 270.0, 90.0],
        # upper-left U, open towards the left wall
        [80.0, 210.0, 90.0, 270.0],
        [30.0, 210.0, 80.0, 220.0],
        [30.0, 260.0, 80.0, 270.0],
        # upper-right U, open towards the right wall
        [210.0, 210.0, 220.0, 270.0],
        [220.0, 210.0, 270.0, 220.0],
        [220.0, 260.0, 270.0, 270.0],
    ]
)
# The solid circle (cx, cy, r), in front of the goal U's opening.
MAZE_CIRCLES = np.array([[150.0, 240.0, 20.0]])
MAZE_REWARD_GOAL = 100.0
MAZE_REWARD_COLLISION = -100.0
MAZE_REWARD_STEP = -0.00001


@nb.njit(cache=True, error_model="numpy")
def maze_blocked(x0: float, y0: float, x1: float, y1: float) -> bool:
    """Whether the move from (x0, y0) to (x1, y1) ends outside the walls or its segment enters an obstacle."""
    if x1 < MAZE_LOW[0] or x1 > MAZE_HIGH[0] or y1 < MAZE_LOW[1] or y1 > MAZE_HIGH[1]:
        return True
    # An axis-parallel segment enters an open rectangle iff its bounding box overlaps the rectangle.
    lo_x, hi_x, lo_y, hi_y = min(x0, x1), max(x0, x1), min(y0, y1), max(y0, y1)
    for r in range(MAZE_RECTANGLES.shape[0]):
        rect = MAZE_RECTANGLES[r]
        if lo_x < rect[2] and hi_x > rect[0] and lo_y < rect[3] and hi_y > rect[1]:
            return True
    # A segment enters an open disc iff its closest point to the centre is nearer than the radius.
    dx, dy = x1 - x0, y1 - y0
    length2 = dx * dx + dy * dy
    for c in range(MAZE_CIRCLES.shape[0]):
        cx, cy, radius = MAZE_CIRCLES[c, 0], MAZE_CIRCLES[c, 1], MAZE_CIRCLES[c, 2]
        t = 0.0 if length2 == 0.0 else min(max(((cx - x0) * dx + (cy - y0) * dy) / length2, 0.0), 1.0)
        ex, ey = x0 + t * dx - cx, y0 + t * dy - cy
        if ex * ex + ey * ey < radius * radius:
            return True
    return False


@nb.njit(cache=True, error_model="numpy")
def maze_step(state: np.ndarray, action: int) -> tuple[float, bool]:
    """One move of section 4.2 on ``state = (x, y)`` in place; returns ``(reward, terminated)``."""
    x1 = state[0] + MAZE_MOVES[action, 0]
    y1 = state[1] + MAZE_MOVES[action, 1]
    # Section 4.2: hitting a wall or an obstacle leaves the position unchanged, -100.
    if maze_blocked(state[0], state[1], x1, y1):
        return MAZE_REWARD_COLLISION, False
    state[0] = x1
    state[1] = y1
    if MAZE_GOAL[0] <= x1 <= MAZE_GOAL[2] and MAZE_GOAL[1] <= y1 <= MAZE_GOAL[3]:
        return MAZE_REWARD_GOAL, True
    return MAZE_REWARD_STEP, False


@nb.njit(cache=True, error_model="numpy")
def start_episode(kind: int, state: np.ndarray, rng: np.ndarray, corner: int) -> None:
    """Put ``state`` at the start of an episode; the maze draws its corner from ``rng`` unless ``corner >= 0``."""
    if kind == MAZE:
        if corner < 0:
            corner = randint(rng, MAZE_STARTS.shape[0])
        state[0] = MAZE_STARTS[corner, 0]
        state[1] = MAZE_STARTS[corner, 1]
    else:
        state[0] = MOUNTAIN_CAR_START[0]
        state[1] = MOUNTAIN_CAR_START[1]
