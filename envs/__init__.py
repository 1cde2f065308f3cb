"""The paper's environments (section 4), installed as ``sb3_ertsq.envs``.

``import sb3_ertsq`` calls :func:`register_envs`, after which ``gym.make("MountainCarEnv-v0")`` and
``gym.make("MazeEnv-v0")`` work; :data:`NATIVE_VEC_ENVS` maps each id to its compiled VecEnv.
"""

from __future__ import annotations

import gymnasium as gym

from sb3_ertsq.envs import maze, mountain_car
from sb3_ertsq.envs.maze import MazeEnv
from sb3_ertsq.envs.mountain_car import MountainCarEnv
from sb3_ertsq.envs.native import NATIVE_VEC_ENVS, MazeVecEnv, MountainCarVecEnv, NativeVecEnv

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


__all__ = [
    "NATIVE_VEC_ENVS",
    "MazeEnv",
    "MazeVecEnv",
    "MountainCarEnv",
    "MountainCarVecEnv",
    "NativeVecEnv",
    "register_envs",
]
