"""MushroomRL's QLearning on a gymnasium toy-text env, timed: run by ``benchmarks/bench_toy_text.py --mushroom-python``
with an interpreter that has mushroom-rl (it does not install beside sb3_ertsq; docs/benchmarks.md says how).

A server: each line on stdin, ``<env id> <steps>``, builds a fresh agent (QLearning with β 0.5, ε-greedy 0.1, γ 0.99:
sb3_ertsq's defaults) on ``gym.make(env id)`` and times ``Core.learn(n_steps=steps, n_steps_per_fit=1)``; the reply
is one JSON line ``{"wall": seconds, "cpu": seconds}``. The env is gymnasium's own, with gym.make's wrappers, behind
MushroomRL's ``Environment`` interface: the observation as the one-element state array MushroomRL's tables index
(Blackjack's tuple as one mixed-radix index), the time limit as the horizon.
"""

from __future__ import annotations

import json
import sys
import time

import gymnasium as gym
import numpy as np
from mushroom_rl.algorithms.value import QLearning
from mushroom_rl.core import Core, Environment, MDPInfo
from mushroom_rl.policy import EpsGreedy
from mushroom_rl.utils.parameters import Parameter
from mushroom_rl.utils.spaces import Discrete


class GymnasiumTable(Environment):
    """A gymnasium env with a Discrete or Tuple-of-Discrete observation space, as a MushroomRL finite env."""

    def __init__(self, env_id: str) -> None:
        self.env = gym.make(env_id)
        space, actions = self.env.observation_space, self.env.action_space
        parts = space.spaces if isinstance(space, gym.spaces.Tuple) else (space,)
        if not all(isinstance(part, gym.spaces.Discrete) for part in parts) or not isinstance(actions, gym.spaces.Discrete):
            raise ValueError(f"{env_id}: needs Discrete (or a Tuple of Discrete) observations and Discrete actions")
        self.sizes = [int(part.n) for part in parts if isinstance(part, gym.spaces.Discrete)]
        spec = self.env.spec
        horizon = (spec.max_episode_steps if spec is not None else None) or np.inf
        info = MDPInfo(Discrete(int(np.prod(self.sizes))), Discrete(int(actions.n)), 0.99, horizon)
        super().__init__(info)
        self._seeded = False

    def _index(self, obs: object) -> np.ndarray:
        values = obs if isinstance(obs, tuple) else (obs,)
        return np.array([int(np.ravel_multi_index(tuple(int(v) for v in values), self.sizes))])

    def seed(self, seed: int) -> None:
        self.env.reset(seed=seed)

    def reset(self, state: object = None) -> np.ndarray:
        obs, _ = self.env.reset()
        return self._index(obs)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, dict]:
        obs, reward, terminated, _, info = self.env.step(int(action[0]))
        return self._index(obs), float(reward), bool(terminated), info


def run(env_id: str, steps: int) -> dict[str, float]:
    np.random.seed(0)
    mdp = GymnasiumTable(env_id)
    mdp.seed(0)
    agent = QLearning(mdp.info, EpsGreedy(epsilon=Parameter(value=0.1)), learning_rate=Parameter(value=0.5))
    core = Core(agent, mdp)
    wall, cpu = time.perf_counter(), time.process_time()
    core.learn(n_steps=steps, n_steps_per_fit=1, quiet=True)
    return {"wall": time.perf_counter() - wall, "cpu": time.process_time() - cpu}


def main() -> None:
    for line in sys.stdin:
        env_id, steps = line.split()
        print(json.dumps(run(env_id, int(steps))), flush=True)


if __name__ == "__main__":
    main()
