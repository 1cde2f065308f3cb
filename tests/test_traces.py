"""Watkins's Q(λ) on the real transitions (``trace_decay``, sb3_ertsq.common.traces): what the first rewarded
episode leaves in Q, the cut at an exploratory action, and SB3's semantics (learn(a) + learn(b), every algorithm)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from sb3_ertsq import ERTSQ, DynaQ, ERQLearning, PrioritizedERTSQ, QLearning, TreeDynaQ


class Recorder(gym.Wrapper):
    """Every transition the env gave: (s, a, r, s', terminated, truncated)."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.transitions: list[tuple[int, int, float, int, bool, bool]] = []

    def reset(self, **kwargs: Any) -> Any:
        observation, info = self.env.reset(**kwargs)
        self.state = int(observation)
        return observation, info

    def step(self, action: Any) -> Any:
        observation, reward, terminated, truncated, info = self.env.step(action)
        self.transitions.append((self.state, int(action), float(reward), int(observation), terminated, truncated))
        self.state = int(observation)
        return observation, reward, terminated, truncated, info


def watkins_q_lambda(transitions: list, shape: tuple[int, int], beta: float, gamma: float, lam: float) -> np.ndarray:
    """Sutton & Barto's Watkins's Q(λ) with replacing traces, tabular, replayed over the recorded transitions."""
    q, z = np.zeros(shape), {}
    for t, (s, a, r, s_next, terminated, truncated) in enumerate(transitions):
        target = r + (0.0 if terminated else gamma * q[s_next].max())
        delta = target - q[s, a]
        z[(s, a)] = 1.0
        for pair, value in z.items():
            q[pair] += beta * delta * value
        if terminated or truncated or t + 1 == len(transitions):
            z = {}
            continue
        a_next = transitions[t + 1][1]
        if q[s_next, a_next] < q[s_next].max():
            z = {}  # an exploratory action: the trace is cut
        else:
            z = {pair: value * (gamma * lam) for pair, value in z.items() if value * (gamma * lam) >= 1e-3}
    return q


@pytest.mark.parametrize(("trace_decay", "exploration_rate"), [(0.5, 0.0), (0.9, 0.0), (0.9, 0.3), (0.7, 1.0)])
def test_q_lambda_is_watkins_with_replacing_traces(trace_decay: float, exploration_rate: float) -> None:
    """A FrozenLake without holes or slipping (every episode ends at the goal, reward 1): the Q-table after many
    episodes is the one Watkins's Q(λ) computes from the same transitions, greedy decays and exploratory cuts included."""
    env = Recorder(gym.make("FrozenLake-v1", desc=["SFF", "FFF", "FFG"], is_slippery=False))
    model = QLearning(env, seed=3, exploration_rate=exploration_rate, learning_rate=0.5, gamma=0.9, trace_decay=trace_decay)
    model.learn(2000)
    transitions = env.transitions
    assert sum(t[4] for t in transitions) > 20  # many episodes reached the goal
    expected = watkins_q_lambda(transitions, model.q_table.shape, 0.5, 0.9, trace_decay)
    np.testing.assert_allclose(model.q_table, expected, rtol=1e-12, atol=1e-14)
    # and the traces carry the first reward back over the whole first episode, where one-step Q-learning moves one pair
    first = next(t for t, transition in enumerate(transitions) if transition[4]) + 1
    traced = watkins_q_lambda(transitions[:first], model.q_table.shape, 0.5, 0.9, trace_decay)
    one_step = watkins_q_lambda(transitions[:first], model.q_table.shape, 0.5, 0.9, 0.0)
    assert np.count_nonzero(one_step) == 1 and np.count_nonzero(traced) > 1


@pytest.mark.parametrize("cls", [QLearning, ERQLearning, DynaQ, TreeDynaQ, ERTSQ, PrioritizedERTSQ])
def test_every_algorithm_learns_with_traces_and_resumes_bit_for_bit(cls: type, tmp_path: Any) -> None:
    once = cls("MountainCarEnv-v0", seed=5, trace_decay=0.8).learn(3000)
    split = cls("MountainCarEnv-v0", seed=5, trace_decay=0.8).learn(1000)
    split.learn(2000, reset_num_timesteps=False)
    assert np.array_equal(split.q_table, once.q_table)
    plain = cls("MountainCarEnv-v0", seed=5).learn(3000)
    assert not np.array_equal(plain.q_table, once.q_table)
    once.save(tmp_path / "model.zip")
    assert cls.load(tmp_path / "model.zip").trace_decay == 0.8


def test_traces_with_tile_coding_and_several_env_copies() -> None:
    from stable_baselines3.common.env_util import make_vec_env

    tiles = {"representation": "tile_coding", "representation_kwargs": {"tilings": 4}}
    model = QLearning(make_vec_env("MountainCar-v0", n_envs=3, seed=0), seed=0, policy_kwargs=tiles, trace_decay=0.9)
    model.learn(3000)
    counts = model._trace_state["trace_counts"]
    assert counts.shape == (3,) and np.all(counts <= 1024) and np.count_nonzero(model.q_table) > 4 * 3


@pytest.mark.parametrize("value", [-0.1, 1.0, float("nan")])
def test_a_trace_decay_outside_zero_to_one_is_refused(value: float) -> None:
    with pytest.raises(ValueError, match="trace_decay"):
        QLearning("MazeEnv-v0", trace_decay=value)
