"""One run of a spec, start to end, in whichever process runs it: learn, evaluate, and return the run's record.

The record (a JSON-ready dict) holds every finished episode's length and return, the greedy evaluation's returns
(where the env has ``evaluation_episodes``), the model's end statistics (the tree's leaves), the timings, and where
it ran: the package version, the git commit and whether the tree was clean. It depends on the run alone: the same
run gives the same episodes on any backend and any machine with the same versions (seeded; tests/test_engine.py).
"""

from __future__ import annotations

import os
import socket
import time
from typing import Any

import numpy as np

from sb3_ertsq.experiment.engine.spec import DQN, Run
from sb3_ertsq.experiment.hyperparams import resolve_hyperparams
from sb3_ertsq.experiment.protocol import EpisodeRecorder
from sb3_ertsq.experiment.provenance import code_state, versions
from sb3_ertsq.experiment.registry import algorithm_class

RECORD_FORMAT = 1
# The greedy evaluation's env is seeded apart from training: this offset plus the training seed.
EVALUATION_SEED_OFFSET = 1_000_000


def make_model(run: Run) -> Any:
    """A fresh model of the run's algorithm on its env, seeded with the run's seed."""
    if run.algo == DQN:
        import torch
        from stable_baselines3 import DQN as SB3DQN

        torch.set_num_threads(1)  # one core per run, as for the others
        return SB3DQN("MlpPolicy", run.env.env_id, seed=run.seed, device="cpu", **run.settings)
    cls = algorithm_class(run.algo)
    return cls(run.env.env_id, seed=run.seed, **resolve_hyperparams(cls, dict(run.settings), {}))


def evaluate(model: Any, env_id: str, seed: int, episodes: int) -> list[float]:
    """The returns of ``episodes`` greedy episodes on an env seeded apart from training."""
    import gymnasium as gym
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor

    env = Monitor(gym.make(env_id))
    env.reset(seed=EVALUATION_SEED_OFFSET + seed)
    try:
        returns, _ = evaluate_policy(model, env, n_eval_episodes=episodes, deterministic=True, return_episode_rewards=True)
    finally:
        env.close()
    return [float(r) for r in np.atleast_1d(np.asarray(returns, dtype=np.float64))]


def execute_run(run: Run) -> dict[str, Any]:
    """Learn ``run`` from scratch and return its record."""
    import sb3_ertsq.envs  # noqa: F401  (registers the built-in envs in a fresh worker)

    started = time.time()
    model = make_model(run)
    recorder = EpisodeRecorder(max_episodes=run.env.episodes)
    wall, cpu = time.perf_counter(), time.process_time()
    try:
        model.learn(run.env.total_timesteps, callback=recorder, log_interval=None)
        learn_seconds, learn_cpu = time.perf_counter() - wall, time.process_time() - cpu
        evaluation = (
            evaluate(model, run.env.env_id, run.seed, run.env.evaluation_episodes) if run.env.evaluation_episodes else None
        )
        extra: dict[str, float] = {}
        tree: Any = getattr(model, "tree_model", None)
        if tree is not None:
            extra = {"n_leaves": float(tree.n_leaves), "depth": float(tree.depth)}
        steps = int(model.num_timesteps)
    finally:
        if hasattr(model, "close"):
            model.close()
        elif getattr(model, "env", None) is not None:
            model.env.close()
    episodes = run.env.episodes
    lengths = recorder.lengths[:episodes] if episodes is not None else recorder.lengths
    returns = recorder.returns[:episodes] if episodes is not None else recorder.returns
    return {
        "format": RECORD_FORMAT,
        "run": run.run_id,
        "method": run.method,
        "settings": run.settings,
        "definition": run.definition(),
        "definition_hash": run.definition_hash(),
        "lengths": [int(v) for v in lengths],
        "returns": [float(v) for v in np.asarray(returns, dtype=np.float64)],
        "evaluation": evaluation,
        "extra": extra,
        "timings": {
            "learn_seconds": learn_seconds,
            "learn_cpu_seconds": learn_cpu,
            "steps": steps,
            "steps_per_second": steps / learn_seconds if learn_seconds > 0 else None,
            "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(started)),
        },
        "provenance": {
            "versions": versions(),
            **code_state(),
            "host": socket.gethostname(),
            "pid": os.getpid(),
        },
    }
