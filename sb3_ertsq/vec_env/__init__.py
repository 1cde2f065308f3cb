"""Every VecEnv the algorithms learn from, and where each step's transitions are read from.

- :func:`make_discretized_vec_env`: whatever env a user passes -> a VecEnv with discretized observations;
- :class:`NativeVecEnv` (``MazeVecEnv``, ``MountainCarVecEnv``): the built-in envs, all copies in one compiled call;
- :class:`GymVecEnv`, :class:`GymVectorVecEnv`: gymnasium's envs through the fast path (``env.step``, then one call);
- ``VecDiscretizeObservation``: discrete(·) over any SB3 VecEnv of Box observations;
- ``TransitionSource``: the buffers the learning loop reads (``sb3_ertsq.vec_env.transitions``).
"""

from sb3_ertsq.vec_env.env_util import make_discretized_vec_env, make_dummy_vec_env
from sb3_ertsq.vec_env.gym_vec_env import GymVecEnv, GymVectorVecEnv
from sb3_ertsq.vec_env.native import NATIVE_VEC_ENVS, MazeVecEnv, MountainCarVecEnv, NativeVecEnv
from sb3_ertsq.vec_env.transitions import TransitionSource, VecEnvTransitions
from sb3_ertsq.vec_env.util import VecEnvWorkerError, describe_env, max_episode_steps
from sb3_ertsq.vec_env.vec_discretize import VecDiscretizeObservation

__all__ = [
    "NATIVE_VEC_ENVS",
    "GymVecEnv",
    "GymVectorVecEnv",
    "MazeVecEnv",
    "MountainCarVecEnv",
    "NativeVecEnv",
    "TransitionSource",
    "VecDiscretizeObservation",
    "VecEnvTransitions",
    "VecEnvWorkerError",
    "describe_env",
    "make_discretized_vec_env",
    "make_dummy_vec_env",
    "max_episode_steps",
]
