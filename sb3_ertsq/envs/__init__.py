"""The paper's environments (section 4) as gymnasium envs: the mountain car of eq. 18 and the 300 x 300 maze.

``import sb3_ertsq`` calls :func:`register_envs`, after which ``gym.make("MountainCarEnv-v0")`` and
``gym.make("MazeEnv-v0")`` work. The envs know nothing of discretization or of VecEnvs: their compiled VecEnvs
(all copies stepped in one call) are :mod:`sb3_ertsq.vec_env.native`'s. The repository's top-level ``envs/`` is this
folder (docs/architecture.md, "One layout").
"""

from __future__ import annotations

import gymnasium as gym

from sb3_ertsq.envs import maze, mountain_car
from sb3_ertsq.envs.maze import MazeEnv
from sb3_ertsq.envs.mountain_car import MountainCarEnv

# (id, entry point, max_episode_steps) of each built-in env.
REGISTRATIONS = (
    (mountain_car.ENV_ID, "sb3_ertsq.envs.mountain_car:MountainCarEnv", mountain_car.MAX_EPISODE_STEPS),
    (maze.ENV_ID, "sb3_ertsq.envs.maze:MazeEnv", maze.MAX_EPISODE_STEPS),
)


def register_envs() -> None:
    """Register the built-in envs with gymnasium; ids already registered are left as they are."""
    for env_id, entry_point, max_episode_steps in REGISTRATIONS:
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry_point, max_episode_steps=max_episode_steps)


__all__ = ["MazeEnv", "MountainCarEnv", "register_envs"]
