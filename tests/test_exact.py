"""sb3_ertsq.experiment.exact: the optimum and a policy's expected return on the real toy-text envs, checked against
episodes run on the envs themselves."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_ertsq import QLearning
from sb3_ertsq.experiment.exact import BlackjackRules, TabularMDP, exact_model, greedy_policy


def episodes_mean(env_id: str, policy: np.ndarray, episodes: int, seed: int, **env_kwargs) -> tuple[float, float]:
    """The mean return of ``policy`` over ``episodes`` episodes of the real env, and its standard error."""
    env = gym.make(env_id, **env_kwargs)
    returns = np.zeros(episodes)
    obs, _ = env.reset(seed=seed)
    for k in range(episodes):
        done = False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(int(policy[obs]))
            returns[k] += float(reward)
            done = terminated or truncated
        obs, _ = env.reset()
    env.close()
    return float(returns.mean()), float(returns.std(ddof=1) / np.sqrt(episodes))


def test_frozen_lake_4x4s_greedy_optimum_succeeds_0_74_of_the_time_within_its_100_steps():
    optimum = exact_model("FrozenLake-v1").optimum()
    assert optimum.value == pytest.approx(0.7402, abs=5e-4)
    assert optimum.value <= optimum.bound < optimum.value + 0.01  # a time-dependent policy does a little better


def test_the_deterministic_envs_optima_are_their_shortest_paths():
    assert exact_model("CliffWalking-v1", {"max_episode_steps": 100}).optimum().value == pytest.approx(-13.0)
    taxi = exact_model("Taxi-v4").optimum()
    assert taxi.value == pytest.approx(taxi.bound) and 7.5 < taxi.value < 8.5  # 20 for the drop-off minus the moves


@pytest.mark.parametrize(
    ("env_id", "episodes"), [("FrozenLake-v1", 20_000), ("FrozenLake8x8-v1", 5_000), ("Blackjack-v1", 20_000)]
)
def test_the_optimal_policy_earns_its_exact_value_on_the_real_env(env_id, episodes):
    exact = exact_model(env_id)
    optimum = exact.optimum()
    assert exact.policy_return(optimum.policy) == pytest.approx(optimum.value)
    mean, error = episodes_mean(env_id, optimum.policy, episodes, seed=7)
    assert abs(mean - optimum.value) < 4 * error + 1e-9


@settings(max_examples=6, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_any_policy_earns_its_exact_value_and_no_more_than_the_optimum(seed):
    rng = np.random.default_rng(seed)
    for env_id, episodes in (("FrozenLake-v1", 4_000), ("Blackjack-v1", 4_000)):
        exact = exact_model(env_id)
        shape = exact.shape if isinstance(exact, BlackjackRules) else exact.start.shape
        n_actions = 2 if isinstance(exact, BlackjackRules) else exact.rewards.shape[1]
        policy = rng.integers(0, n_actions, size=shape)
        value = exact.policy_return(policy)
        assert value <= exact.optimum().value + 1e-12
        mean, error = episodes_mean(env_id, policy, episodes, seed=seed % 10_000)
        assert abs(mean - value) < 4.5 * error + 1e-9, (env_id, mean, value, error)


def test_the_time_limit_truncates_a_policys_return():
    # CliffWalking's all-left policy never leaves the start: -1 per step until the limit
    for limit in (10, 100):
        cliff = exact_model("CliffWalking-v1", {"max_episode_steps": limit})
        assert isinstance(cliff, TabularMDP)
        assert cliff.policy_return(np.full(48, 3)) == pytest.approx(-float(limit))


def test_envs_without_a_table_or_a_time_limit_are_refused_saying_what_to_give():
    with pytest.raises(ValueError, match=r"CliffWalking-v1 has no time limit.*max_episode_steps"):
        exact_model("CliffWalking-v1")
    with pytest.raises(ValueError, match=r"CartPole-v1: no transition table"):
        exact_model("CartPole-v1")


@pytest.mark.parametrize("env_id", ["FrozenLake-v1", "Blackjack-v1"])
def test_a_models_greedy_policy_is_its_q_tables_argmax_per_observation(env_id):
    model = QLearning(env_id, seed=0).learn(3_000)
    exact = exact_model(env_id)
    policy = greedy_policy(model, exact)
    if isinstance(exact, BlackjackRules):
        for obs in [(14, 10, 0), (20, 3, 1), (5, 1, 0)]:
            assert policy[obs] == model.predict(obs, deterministic=True)[0]
    else:
        np.testing.assert_array_equal(policy, model.q_table.argmax(axis=1))
