"""What the package reads off any VecEnv: its env id and time limit for messages and budgets, and the error of a
``SubprocVecEnv`` whose worker died (SB3's own waits forever or says nothing; docs/reliability.md).
"""

from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper


def _innermost(venv: VecEnv | None) -> Any:
    """The VecEnv under all VecEnvWrappers."""
    inner: Any = venv
    while isinstance(inner, VecEnvWrapper):
        inner = inner.venv
    return inner


def _first_spec(inner: Any) -> Any:
    """The gymnasium spec of the first env copy of a VecEnv (None when there is none or it cannot be read)."""
    if isinstance(inner, DummyVecEnv):
        return inner.envs[0].spec
    if not isinstance(inner, VecEnv):
        return None
    try:
        # has_attr first: SB3's SubprocVecEnv worker dies on a get_attr of a missing attribute
        return inner.get_attr("spec", indices=[0])[0] if inner.has_attr("spec") else None
    except (AttributeError, EOFError, OSError):
        return None


def env_id_of(venv: VecEnv | None) -> str | None:
    """The registered id of a VecEnv's env (None when it has none)."""
    inner = _innermost(venv)
    env_id = getattr(inner, "env_id", None) or getattr(_first_spec(inner), "id", None)
    return str(env_id) if env_id else None


def env_observation_space(venv: VecEnv) -> gym.spaces.Space:
    """The observation space of the env beneath discrete(·): what its observations are and ``predict`` takes. A
    VecEnv the user gave already discretized has no space beneath: its own is returned."""
    layer: Any = venv
    while True:
        space = layer.__dict__.get("env_observation_space")  # (VecEnvWrapper's getattr would look below it)
        if space is not None:
            return space
        if not isinstance(layer, VecEnvWrapper):
            return venv.observation_space
        layer = layer.venv


def describe_env(venv: VecEnv | None) -> str:
    """The env id of a VecEnv (its class name when it has none), for messages."""
    inner = _innermost(venv)
    env_id = env_id_of(inner)
    if env_id is None:
        # the class of the (first) gymnasium env: DummyVecEnv's, or the fast path's GymVecEnv's
        single = inner.envs[0] if isinstance(inner, DummyVecEnv) else getattr(inner, "env", None)
        if isinstance(single, gym.Env):
            env_id = type(single.unwrapped).__name__
    return str(env_id or type(inner).__name__)


def max_episode_steps(venv: VecEnv | None) -> int | None:
    """The env's time limit (steps per episode), or None when it has none or it cannot be read."""
    inner = _innermost(venv)
    limit = getattr(inner, "max_episode_steps", None)
    if limit is None:
        limit = getattr(_first_spec(inner), "max_episode_steps", None)
    return int(limit) if isinstance(limit, (int, np.integer)) and limit > 0 else None


class VecEnvWorkerError(RuntimeError):
    """A worker process of a ``SubprocVecEnv`` died; the VecEnv has been shut down (its ``close()`` returns at once)."""


# What SB3's SubprocVecEnv raises when a worker process is gone
DEAD_WORKER_ERRORS = (EOFError, BrokenPipeError, ConnectionResetError)


# How long the workers get to exit once their pipes are closed
WORKER_EXIT_SECONDS = 3.0


def dead_worker_error(venv: VecEnv, error: BaseException) -> VecEnvWorkerError:
    """The error naming the dead workers of ``venv`` (SB3's SubprocVecEnv), after shutting it down without hanging.

    SB3's ``close()`` waits on every worker while a step is pending, forever when one is dead: the pending state is
    dropped, the pipes closed and the remaining workers terminated, so that a later ``close()`` returns at once.
    """
    inner = _innermost(venv)
    processes = list(getattr(inner, "processes", []))
    # with the pipes closed, healthy workers leave their loop (exit code 0); a worker that failed exits with 1
    for remote in getattr(inner, "remotes", []):
        remote.close()
    deadline = time.monotonic() + WORKER_EXIT_SECONDS
    for process in processes:
        process.join(timeout=max(deadline - time.monotonic(), 0.01))
        if process.is_alive():
            process.terminate()
            process.join(timeout=1.0)
    dead = [(k, p.pid, p.exitcode) for k, p in enumerate(processes) if p.exitcode not in (0, None, -15)]
    if hasattr(inner, "waiting"):
        inner.waiting = False
        inner.closed = True
    if dead:
        named = ", ".join(f"worker {k} (pid {pid}, exit code {code})" for k, pid, code in dead)
        return VecEnvWorkerError(
            f"{describe_env(venv)}: {named} of the {type(inner).__name__} died while stepping (a worker prints its "
            f"error on stderr; this process saw {type(error).__name__}); the VecEnv is closed"
        )
    return VecEnvWorkerError(
        f"{describe_env(venv)}: lost the connection to the workers of the {type(inner).__name__} "
        f"({type(error).__name__}: {error}); the VecEnv is closed"
    )
