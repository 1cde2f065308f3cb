"""The fast path of gymnasium envs (GymVecEnv, GymVectorVecEnv) learns exactly what the DummyVecEnv path learns.

The reference is what an explicit ``DummyVecEnv([DiscretizeObservation(Monitor(env))])`` gives for the same seed: the
same Q-table, the same episodes in ``ep_info_buffer``, the same callback calls and the same terminated/truncated
split, on real gymnasium envs with short time limits so that both kinds of episode end occur.
"""

from __future__ import annotations

import csv
import math
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback, EvalCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_ertsq import ERTSQ, DiscretizeObservation, NonFiniteValueError, QLearning
from sb3_ertsq.vec_env.env_util import make_discretized_vec_env
from sb3_ertsq.vec_env.gym_vec_env import GymVecEnv, GymVectorVecEnv

CARTPOLE_BOUNDS = ([-4.8, -3.0, -0.42, -3.5], [4.8, 3.0, 0.42, 3.5])
# (env id, time limit, bounds): CartPole ends both ways within 25 steps; MountainCar is always truncated.
CASES = [("CartPole-v1", 25, CARTPOLE_BOUNDS), ("MountainCar-v0", 40, None)]
BINS = 6
SEED = 11


class Recorder(BaseCallback):
    """Keeps, per call, the rewards, the dones, and the truncation flag of every ended episode's info."""

    def __init__(self) -> None:
        super().__init__()
        self.rewards: list[list[float]] = []
        self.dones: list[list[bool]] = []
        self.truncated: list[bool] = []

    def _on_step(self) -> bool:
        dones = self.locals["dones"]
        self.rewards.append(np.asarray(self.locals["rewards"]).tolist())
        self.dones.append(np.asarray(dones).tolist())
        for k in np.flatnonzero(dones):
            self.truncated.append(bool(self.locals["infos"][k]["TimeLimit.truncated"]))
        return True


def dummy_env(env_id: str, limit: int, bounds: Any, n_envs: int = 1) -> DummyVecEnv:
    """The reference path: SB3's DummyVecEnv over DiscretizeObservation(Monitor(gym.make(...)))."""
    return DummyVecEnv(
        [
            lambda: DiscretizeObservation(Monitor(gym.make(env_id, max_episode_steps=limit)), bins=BINS, bounds=bounds)
            for _ in range(n_envs)
        ]
    )


def learn(algo: type, env: Any, bounds: Any, steps: int) -> tuple[Any, Recorder]:
    model = algo(env, bins=BINS, bounds=bounds, seed=SEED, stats_window_size=10_000)
    recorder = Recorder()
    model.learn(steps, callback=recorder)
    return model, recorder


def episodes(model: Any) -> list[tuple[float, int]]:
    return [(info["r"], info["l"]) for info in model.ep_info_buffer]


def assert_same_learning(fast: tuple[Any, Recorder], reference: tuple[Any, Recorder]) -> None:
    (model, recorder), (ref_model, ref_recorder) = fast, reference
    np.testing.assert_array_equal(model.q_table, ref_model.q_table)
    assert episodes(model) == episodes(ref_model)
    assert model._episode_num == ref_model._episode_num
    assert recorder.n_calls == ref_recorder.n_calls
    assert recorder.rewards == ref_recorder.rewards
    assert recorder.dones == ref_recorder.dones
    assert recorder.truncated == ref_recorder.truncated


@pytest.mark.parametrize("algo", [QLearning, ERTSQ])
@pytest.mark.parametrize(("env_id", "limit", "bounds"), CASES)
def test_single_env_learns_as_dummy_vec_env(algo, env_id, limit, bounds):
    """A gym.make env takes the fast path and learns exactly what DummyVecEnv(Monitor(...)) learns for the seed."""
    fast = learn(algo, gym.make(env_id, max_episode_steps=limit), bounds, 3000)
    assert isinstance(fast[0].get_env(), GymVecEnv)
    reference = learn(algo, dummy_env(env_id, limit, bounds), bounds, 3000)
    assert_same_learning(fast, reference)
    truncated = fast[1].truncated
    if env_id == "CartPole-v1":
        assert True in truncated and False in truncated
    else:
        assert truncated and all(truncated)


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
@pytest.mark.parametrize(("env_id", "limit", "bounds"), CASES)
def test_vector_env_learns_as_dummy_vec_env(env_id, limit, bounds, mode):
    """gym.make_vec (sync, 3 copies) in either autoreset mode learns exactly what a 3-copy DummyVecEnv learns."""
    vector_env = gym.make_vec(
        env_id, 3, vectorization_mode="sync", vector_kwargs={"autoreset_mode": mode}, max_episode_steps=limit
    )
    fast = learn(QLearning, vector_env, bounds, 3000)
    assert isinstance(fast[0].get_env(), GymVectorVecEnv)
    reference = learn(QLearning, dummy_env(env_id, limit, bounds, n_envs=3), bounds, 3000)
    assert_same_learning(fast, reference)


def test_a_vector_env_that_cannot_reset_single_copies_is_refused():
    """CartPole's own numpy vector env autoresets on the next step and has no partial reset: a clear ValueError."""
    with pytest.raises(ValueError, match="vectorization_mode='sync'"):
        QLearning(gym.make_vec("CartPole-v1", 2, vectorization_mode="vector_entry_point"), bounds=CARTPOLE_BOUNDS)


def test_ids_take_the_fast_path_and_public_step_matches_dummy_vec_env():
    """A gymnasium id takes the fast path; step() gives DummyVecEnv's observations, rewards, dones and infos."""
    model = QLearning("CartPole-v1", bins=BINS, bounds=CARTPOLE_BOUNDS, seed=0)
    fast = model.get_env()
    assert isinstance(fast, GymVecEnv) and fast.env_is_wrapped(Monitor) == [True]
    reference = dummy_env("CartPole-v1", 500, CARTPOLE_BOUNDS)
    for venv in (fast, reference):
        venv.seed(5)
    obs, ref_obs = fast.reset(), reference.reset()
    actions = np.random.default_rng(0).integers(2, size=300)
    n_done = 0
    for action in actions:
        np.testing.assert_array_equal(obs["state"], ref_obs["state"])
        np.testing.assert_array_equal(obs["cell"], ref_obs["cell"])
        obs, rewards, dones, infos = fast.step(np.array([action]))
        ref_obs, ref_rewards, ref_dones, ref_infos = reference.step(np.array([action]))
        np.testing.assert_array_equal(rewards, ref_rewards)
        np.testing.assert_array_equal(dones, ref_dones)
        info, ref_info = infos[0], ref_infos[0]
        assert info.keys() == ref_info.keys()
        assert info["TimeLimit.truncated"] == ref_info["TimeLimit.truncated"]
        if dones[0]:
            n_done += 1
            assert {k: v for k, v in info["episode"].items() if k != "t"} == {
                k: v for k, v in ref_info["episode"].items() if k != "t"
            }
            np.testing.assert_array_equal(info["terminal_observation"]["state"], ref_info["terminal_observation"]["state"])
            assert info["terminal_observation"]["cell"] == ref_info["terminal_observation"]["cell"]
    assert n_done > 5
    assert fast.get_attr("spec")[0].id == "CartPole-v1"
    assert fast.env_method("get_wrapper_attr", "spec")[0].id == "CartPole-v1"


def test_an_env_with_its_own_monitor_is_not_counted_twice(tmp_path):
    """A Monitor the user added keeps writing the episodes; the fast path adds none of its own."""
    env = Monitor(gym.make("CartPole-v1"))
    model = QLearning(env, bins=BINS, bounds=CARTPOLE_BOUNDS, seed=0, stats_window_size=10_000)
    assert not model.get_env().episode_statistics
    model.learn(2000)
    assert [info["r"] for info in model.ep_info_buffer] == env.get_episode_rewards()
    assert model._episode_num == len(env.get_episode_rewards())


def test_float64_and_list_observations_take_the_converting_path():
    """Observations of another dtype than the space's, or lists, learn what float32 arrays learn (no fast entry)."""

    class AsList(gym.ObservationWrapper):
        def observation(self, observation: Any) -> Any:
            return observation.astype(np.float64).tolist()

    fast = learn(QLearning, gym.make("CartPole-v1", max_episode_steps=25), CARTPOLE_BOUNDS, 1500)
    converted = learn(QLearning, AsList(gym.make("CartPole-v1", max_episode_steps=25)), CARTPOLE_BOUNDS, 1500)
    assert_same_learning(converted, fast)


def test_eval_and_checkpoint_callbacks_and_the_logger(tmp_path):
    """EvalCallback and CheckpointCallback run on the fast path, and Monitor's statistics reach the logger."""
    model = QLearning(gym.make("CartPole-v1"), bins=BINS, bounds=CARTPOLE_BOUNDS, seed=0)
    model.set_logger(configure(str(tmp_path / "log"), ["csv"]))
    # an eval env of the training env's type (SB3 warns otherwise), evaluated through its public step() and Monitor infos
    eval_env, _ = make_discretized_vec_env(gym.make("CartPole-v1"), grid=model.grid)
    evaluation = EvalCallback(eval_env, eval_freq=1000, n_eval_episodes=2, log_path=str(tmp_path / "eval"))
    checkpoint = CheckpointCallback(save_freq=1500, save_path=str(tmp_path / "ckpt"), name_prefix="cartpole")
    # log_interval=1: the logs are written at every episode end, the last one after the last episode
    model.learn(3000, callback=CallbackList([evaluation, checkpoint]), log_interval=1)
    model.logger.close()
    assert evaluation.n_calls == 3000 and len(evaluation.evaluations_timesteps) == 3
    # CartPole's return is its length: the evaluation read Monitor's "episode" infos of the eval env
    assert np.array_equal(np.asarray(evaluation.evaluations_results), np.asarray(evaluation.evaluations_length))
    saved = sorted((tmp_path / "ckpt").glob("cartpole_*_steps.zip"))
    assert [path.name for path in saved] == ["cartpole_1500_steps.zip", "cartpole_3000_steps.zip"]
    loaded = QLearning.load(saved[-1], env=gym.make("CartPole-v1"))
    np.testing.assert_array_equal(loaded.q_table, model.q_table)
    assert isinstance(loaded.get_env(), GymVecEnv)
    loaded.learn(500)
    with open(tmp_path / "log" / "progress.csv", newline="") as handle:
        means = [float(row["rollout/ep_rew_mean"]) for row in csv.DictReader(handle) if row["rollout/ep_rew_mean"]]
    assert means and means[-1] == pytest.approx(np.mean([info["r"] for info in model.ep_info_buffer]))


@pytest.mark.parametrize("where", ["reward", "observation"])
def test_non_finite_steps_are_still_refused(where):
    """A NaN reward or observation from a gymnasium env raises NonFiniteValueError naming the env; Q is untouched."""

    class Poisoned(gym.Wrapper):
        def __init__(self, env: gym.Env) -> None:
            super().__init__(env)
            self.steps = 0

        def step(self, action: Any) -> Any:
            obs, reward, terminated, truncated, info = self.env.step(action)
            self.steps += 1
            if self.steps == 40:
                if where == "reward":
                    reward = math.nan
                else:
                    obs = np.full_like(obs, np.nan)
            return obs, reward, terminated, truncated, info

    model = QLearning(Poisoned(gym.make("CartPole-v1")), bins=BINS, bounds=CARTPOLE_BOUNDS, seed=0)
    with pytest.raises(NonFiniteValueError, match=r"CartPole-v1.*timestep 40"):
        model.learn(1000)
    assert np.all(np.isfinite(model.q_table))


def test_a_wrong_observation_size_is_named():
    """An env whose observations do not have the space's size gets an error naming the observation and the space."""

    class Short(gym.ObservationWrapper):
        def observation(self, observation: Any) -> Any:
            return observation[:3]

    model = QLearning(Short(gym.make("CartPole-v1")), bins=BINS, bounds=CARTPOLE_BOUNDS, seed=0)
    with pytest.raises(ValueError, match=r"shape \(3,\).*4 values per env copy"):
        model.learn(10)
