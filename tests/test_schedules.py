"""β and ε as SB3 schedules (sb3_ertsq.common.schedules): applied where the kernels use them, logged, and saved."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from model_files import data_of, saved, with_data
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import ConstantSchedule, LinearSchedule
from stable_baselines3.common.vec_env import DummyVecEnv

import sb3_ertsq
from sb3_ertsq import ERTSQ, QLearning
from sb3_ertsq.common.schedules import SCHEDULE_REFRESH_STEPS
from sb3_ertsq.representation.discretize import DiscretizeObservation

STEPS = 6_000


class QSnapshot(BaseCallback):
    """Copies the Q-table once ``at`` env steps have been made."""

    def __init__(self, at: int) -> None:
        super().__init__()
        self.at = at
        self.q: np.ndarray | None = None

    def _on_step(self) -> bool:
        if self.q is None and self.num_timesteps >= self.at:
            self.q = self.model.q_table.copy()
        return True


class EpsilonTrace(BaseCallback):
    """Records ε and β as the model holds them at every step."""

    def __init__(self) -> None:
        super().__init__()
        self.epsilon: list[float] = []
        self.beta: list[float] = []

    def _on_step(self) -> bool:
        self.epsilon.append(self.model.epsilon)
        self.beta.append(self.model.beta)
        return True


def test_a_schedule_of_constant_values_learns_what_the_constants_learn(algo):
    """A schedule that always gives β and ε is re-bound every SCHEDULE_REFRESH_STEPS and changes nothing."""
    plain = algo("MountainCarEnv-v0", learning_rate=0.5, exploration_rate=0.2, seed=4)
    plain.learn(STEPS)
    scheduled = algo("MountainCarEnv-v0", learning_rate=ConstantSchedule(0.5), exploration_rate=lambda _: 0.2, seed=4)
    assert scheduled.scheduled and not plain.scheduled
    scheduled.learn(STEPS)
    np.testing.assert_array_equal(scheduled.q_table, plain.q_table)


@pytest.mark.parametrize("planner", ["inline", "lockstep", "async"])
def test_a_learning_rate_that_falls_to_almost_zero_stops_learning(planner):
    """After β drops to 1e-12 halfway, the real updates and every planning update (in the planner process too) barely
    move Q; before it, they moved it a lot. So the kernels, and the planner process, use the scheduled β."""
    half = STEPS // 2
    model = ERTSQ(
        "MountainCarEnv-v0",
        learning_rate=lambda progress: 0.7 if progress > 0.5 else 1e-12,
        planner=planner,
        planning_steps=5,
        seed=2,
    )
    early, late = QSnapshot(half // 2), QSnapshot(half + 2 * SCHEDULE_REFRESH_STEPS)
    with model:
        model.learn(STEPS, callback=[early, late])
    assert early.q is not None and late.q is not None
    moved_before = np.abs(late.q - early.q).max()
    moved_after = np.abs(model.q_table - late.q).max()
    assert moved_before > 0.1
    assert moved_after < 1e-8


def test_dqn_exploration_schedule():
    """ε falls linearly from exploration_initial_eps to exploration_final_eps over exploration_fraction, then stays."""
    trace = EpsilonTrace()
    model = QLearning(
        "MountainCarEnv-v0", exploration_fraction=0.5, exploration_initial_eps=1.0, exploration_final_eps=0.02, seed=0
    )
    model.learn(10_000, callback=trace)
    eps = np.array(trace.epsilon)
    expected = LinearSchedule(1.0, 0.02, 0.5)
    # refreshed every SCHEDULE_REFRESH_STEPS: at most one refresh behind the schedule's exact value
    for index in range(0, 10_000, 250):
        steps = index + 1
        exact = expected(1 - steps / 10_000)
        held = expected(1 - max(steps - SCHEDULE_REFRESH_STEPS, 0) / 10_000)
        assert exact - 1e-12 <= eps[index] <= held + 1e-12
    assert np.all(np.diff(eps) <= 0)
    assert eps[-1] == pytest.approx(0.02)
    assert model.epsilon == pytest.approx(0.02)


def test_exploration_final_eps_defaults_to_exploration_rate():
    model = QLearning("MountainCarEnv-v0", exploration_rate=0.07, exploration_fraction=0.1)
    assert model.exploration_schedule(0.0) == pytest.approx(0.07)
    assert model.epsilon == pytest.approx(1.0)


def test_two_exploration_schedules_are_refused():
    with pytest.raises(ValueError, match="exploration_fraction"):
        QLearning("MountainCarEnv-v0", exploration_rate=lambda p: 0.1 * p, exploration_fraction=0.1)


def test_exploration_actually_follows_the_schedule():
    """With ε falling to 0, the last part of learning acts greedily: every action is an argmax of Q."""

    class Greedy(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.greedy: list[bool] = []

        def _on_step(self) -> bool:
            # the action the kernel chose for the observation the env now shows (DummyVecEnv's buffer)
            cell = int(self.training_env.buf_obs["cell"][0])
            action = int(self.locals["actions"][0])
            q = self.model.q_table[cell]
            self.greedy.append(bool(q[action] == q.max()))
            return True

    env = DummyVecEnv([lambda: DiscretizeObservation(gym.make("MazeEnv-v0"), bins=20)])
    model = QLearning(env, exploration_fraction=0.5, exploration_initial_eps=1.0, exploration_final_eps=0.0, seed=1)
    probe = Greedy()
    model.learn(20_000, callback=probe)
    greedy = np.array(probe.greedy)
    assert greedy[:2_000].mean() < 0.7  # ε near 1: mostly random (4 actions)
    assert greedy[11_000:].all()


def test_schedules_are_logged(tmp_path):
    """train/learning_rate and rollout/exploration_rate follow the schedules in the TensorBoard file."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    model = QLearning(
        "MountainCarEnv-v0",
        learning_rate=LinearSchedule(0.5, 0.1, 1.0),
        exploration_fraction=0.5,
        seed=0,
        tensorboard_log=str(tmp_path),
    )
    model.learn(40_000, log_interval=1, tb_log_name="run")
    events = EventAccumulator(str(next(tmp_path.glob("run_*"))))
    events.Reload()
    beta = [s.value for s in events.Scalars("train/learning_rate")]
    eps = [s.value for s in events.Scalars("rollout/exploration_rate")]
    assert len(beta) >= 3 and len(eps) >= 3
    assert np.all(np.diff(beta) <= 0) and beta[0] > beta[-1]
    assert np.all(np.diff(eps) <= 0) and eps[0] > eps[-1]


def test_sb3_schedules_survive_save_and_load(tmp_path):
    model = QLearning("MountainCarEnv-v0", learning_rate=LinearSchedule(0.5, 0.1, 1.0), exploration_fraction=0.3, seed=0)
    model.learn(5_000)
    model.save(tmp_path / "m.zip")
    loaded = QLearning.load(tmp_path / "m.zip", env="MountainCarEnv-v0")
    assert isinstance(loaded.learning_rate, LinearSchedule)
    assert repr(loaded.learning_rate) == repr(model.learning_rate)
    assert loaded.exploration_fraction == 0.3
    # β and ε where the saved progress left them
    assert loaded.beta == model.beta and loaded.epsilon == model.epsilon
    loaded.learn(1_000, reset_num_timesteps=False)


def test_a_function_is_saved_as_its_current_value_with_a_warning(tmp_path):
    model = QLearning("MountainCarEnv-v0", learning_rate=lambda progress: 0.1 + 0.4 * progress, seed=0)
    model.learn(2_000)
    with pytest.warns(UserWarning, match="cannot hold"):
        model.save(tmp_path / "m.zip")
    loaded = QLearning.load(tmp_path / "m.zip")
    assert loaded.learning_rate == pytest.approx(model.beta)
    # given again at load, the schedule goes on
    again = QLearning.load(tmp_path / "m.zip", learning_rate=lambda progress: 0.1 + 0.4 * progress)
    assert callable(again.learning_rate)


def test_a_damaged_saved_schedule_is_refused():
    from sb3_ertsq.common.model_file import DamagedModelFileError

    raw = saved(QLearning("MountainCarEnv-v0", learning_rate=LinearSchedule(0.5, 0.1, 1.0)))
    data = data_of(raw)
    data["arguments"]["learning_rate"] = {"schedule": "os.system", "start": 1}
    with pytest.raises(DamagedModelFileError, match="learning_rate"):
        QLearning.load(with_data(raw, data))


def test_files_without_the_exploration_arguments_load():
    """Files written before exploration_fraction & co. existed take their defaults."""
    model = QLearning("MountainCarEnv-v0", seed=0)
    raw = saved(model)
    data = data_of(raw)
    for name in ("exploration_fraction", "exploration_initial_eps", "exploration_final_eps"):
        del data["arguments"][name]
    loaded = QLearning.load(with_data(raw, data))
    assert loaded.exploration_fraction is None and loaded.epsilon == model.epsilon


def test_predict_explores_with_the_current_epsilon():
    model = QLearning("MazeEnv-v0", exploration_rate=lambda progress: 0.8 if progress < 0.5 else 0.1)
    model.learn(2_000)
    assert model.epsilon == 0.8
    obs = np.zeros((2_000, 2)) + 50.0
    greedy, _ = model.predict(obs, deterministic=True)
    acted, _ = model.predict(obs, deterministic=False)
    share = float(np.mean(acted == greedy))
    # ε is about 0.8 here: about 1 - 0.8 * 3/4 = 0.4 of the actions are the greedy one
    assert 0.3 < share < 0.5


def test_every_algorithm_takes_the_schedule_arguments():
    for name in ("QLearning", "ERQLearning", "DynaQ", "TreeDynaQ", "ERTSQ"):
        cls = getattr(sb3_ertsq, name)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            model = cls("MountainCarEnv-v0", learning_rate=LinearSchedule(0.9, 0.1, 1.0), exploration_fraction=0.2)
        assert model.beta == pytest.approx(0.9) and model.epsilon == pytest.approx(1.0)
