"""The SB3 contract, for every algorithm: construction, learning with callbacks, predict, save/load, determinism."""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.callbacks import (
    BaseCallback,
    CallbackList,
    CheckpointCallback,
    EvalCallback,
    StopTrainingOnMaxEpisodes,
    StopTrainingOnRewardThreshold,
)
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

from sb3_ertsq.common import model_file
from sb3_ertsq.common.model_file import DamagedModelFileError
from sb3_ertsq.vec_env.gym_vec_env import GymVecEnv

BUILT_IN = ["MountainCarEnv-v0", "MazeEnv-v0"]


class CountingCallback(BaseCallback):
    """Counts on_step calls and the timesteps it saw."""

    def __init__(self) -> None:
        super().__init__()
        self.seen: list[int] = []

    def _on_step(self) -> bool:
        self.seen.append(self.num_timesteps)
        return True


def same_arrays(params_a: dict, params_b: dict) -> bool:
    """Whether two get_parameters() results hold identical arrays (bit for bit)."""
    if params_a.keys() != params_b.keys():
        return False
    for name in params_a:
        if params_a[name].keys() != params_b[name].keys():
            return False
        for key in params_a[name]:
            if not np.array_equal(params_a[name][key].numpy(), params_b[name][key].numpy()):
                return False
    return True


@pytest.mark.parametrize("env_id", BUILT_IN)
def test_env_id_first(algo, env_id):
    """The env id may be the first positional argument, and policy defaults to the tabular one."""
    model = algo(env_id, seed=0)
    model.learn(300)
    assert model.num_timesteps == 300
    assert model.policy_class.__name__ == "TabularPolicy"


def test_construct_every_way(algo):
    """policy=/env= keywords, a gymnasium env, and DummyVecEnv with several copies all build and learn."""
    for env in ["MazeEnv-v0", gym.make("MazeEnv-v0"), make_vec_env("MazeEnv-v0", n_envs=3, seed=1)]:
        model = algo(policy="TabularPolicy", env=env, seed=0)
        model.learn(150)
        assert model.num_timesteps >= 150
        assert model.q_table.shape[1] == 4


def test_subproc_vec_env_from_pytest(algo):
    """make_vec_env(..., vec_env_cls=SubprocVecEnv) works as typed, without the module:id form."""
    venv = make_vec_env("MountainCarEnv-v0", n_envs=2, vec_env_cls=SubprocVecEnv, seed=3)
    try:
        model = algo("TabularPolicy", venv, seed=0)
        model.learn(200)
        assert model.num_timesteps == 200
    finally:
        venv.close()


@pytest.mark.parametrize(
    ("env_id", "kwargs"),
    [
        ("MountainCar-v0", {"bins": 12}),
        ("Acrobot-v1", {"bins": 4}),
        ("CartPole-v1", {"bins": 6, "bounds": ([-2.4, -3.0, -0.21, -3.5], [2.4, 3.0, 0.21, 3.5])}),
    ],
)
def test_gymnasium_envs(algo, env_id, kwargs):
    """Any Box-observation, Discrete-action gymnasium env works given discretizer settings."""
    model = algo(env_id, seed=0, **kwargs)
    model.learn(300)
    n_cells = int(np.prod(np.broadcast_to(kwargs["bins"], model.observation_space.shape)))
    assert model.q_table.shape == (n_cells, model.action_space.n)


class _TextEnv(gym.Env):
    """An env whose observations are text: no table indexes them."""

    observation_space = gym.spaces.Text(5)
    action_space = gym.spaces.Discrete(2)


def test_bad_envs(algo):
    """Non-Discrete actions, observations neither Box nor discrete, and infinite bounds are refused with clear errors."""
    with pytest.raises(TypeError, match="Discrete action space"):
        algo("Pendulum-v1")
    with pytest.raises(TypeError, match="a flat Box observation space, a discrete one"):
        algo(_TextEnv())
    with pytest.raises(ValueError, match="dimension 1 has infinite bounds"):
        algo("CartPole-v1")


@pytest.mark.parametrize("n_envs", [1, 3])
def test_callback_every_step(algo, n_envs):
    """The callback runs once per VecEnv step, seeing num_timesteps grow by n_envs each time."""
    venv = make_vec_env("MazeEnv-v0", n_envs=n_envs, seed=0)
    model = algo("TabularPolicy", venv, seed=0)
    counter = CountingCallback()
    model.learn(30 * n_envs, callback=counter)
    assert counter.seen == [n_envs * (k + 1) for k in range(30)]


# SB3's EvalCallback warns whenever the eval env's class differs from the training env's: here a plain gymnasium env
# evaluates a model that trains in the native VecEnv, on purpose.
@pytest.mark.filterwarnings("ignore:Training and eval env are not of the same type")
def test_sb3_callbacks(algo, tmp_path):
    """EvalCallback, CheckpointCallback, StopTrainingOnMaxEpisodes, CallbackList and plain lists all work."""
    model = algo("MountainCarEnv-v0", seed=0)
    eval_env = Monitor(gym.make("MountainCarEnv-v0", max_episode_steps=50))
    stop_on_reward = StopTrainingOnRewardThreshold(reward_threshold=-1e9)  # any evaluation stops training
    evaluation = EvalCallback(
        eval_env, eval_freq=500, n_eval_episodes=1, callback_on_new_best=stop_on_reward, log_path=str(tmp_path / "eval")
    )
    checkpoints = CheckpointCallback(save_freq=200, save_path=str(tmp_path / "ckpt"), name_prefix="m")
    model.learn(5000, callback=CallbackList([evaluation, checkpoints]))
    assert model.num_timesteps == 500  # stopped by the reward threshold at the first evaluation
    assert sorted(p.name for p in (tmp_path / "ckpt").iterdir()) == ["m_200_steps.zip", "m_400_steps.zip"]
    assert (tmp_path / "eval" / "evaluations.npz").exists()

    maze = algo("MazeEnv-v0", seed=0)
    maze.learn(10**7, callback=[StopTrainingOnMaxEpisodes(max_episodes=2), CountingCallback()])
    assert maze._episode_num == 2


def test_progress_bar_and_reset_num_timesteps(algo):
    """progress_bar=True works, and reset_num_timesteps=False keeps counting across learn() calls."""
    model = algo("MazeEnv-v0", seed=0)
    model.learn(200, progress_bar=True)
    model.learn(100, reset_num_timesteps=False)
    assert model.num_timesteps == 300


def _env_kinds() -> dict[str, tuple[object, gym.spaces.Space]]:
    """Each kind of env a model takes, with the observation space its user sees."""
    from sb3_ertsq import DiscretizeObservation

    car, cart = gym.make("MountainCar-v0"), gym.make("CartPole-v1")
    discretized = make_vec_env("MountainCar-v0", 2, wrapper_class=DiscretizeObservation, wrapper_kwargs={"bins": 5})
    return {
        "a built-in id": ("MazeEnv-v0", gym.make("MazeEnv-v0").observation_space),
        "a gymnasium env": (car, car.observation_space),
        "a VecEnv": (make_vec_env("MountainCar-v0", 2), car.observation_space),
        "a vector env": (gym.make_vec("CartPole-v1", 2, vectorization_mode="sync"), cart.observation_space),
        "a discretized VecEnv": (discretized, discretized.observation_space),
    }


@pytest.mark.parametrize("kind", list(_env_kinds()))
def test_the_models_observation_space_is_the_envs(algo, kind, tmp_path):
    """``model.observation_space == env.observation_space`` (as for every SB3 algorithm), kept by save/load and by
    set_env; the table's discretized space ``{"state", "cell"}`` is ``model.discretized_observation_space``."""
    env, space = _env_kinds()[kind]
    bounds = ([-2.4, -3.0, -0.21, -3.5], [2.4, 3.0, 0.21, 3.5]) if "vector" in kind else None
    model = algo(env, seed=0, bins=None if "discretized" in kind else 5, bounds=bounds)
    assert model.observation_space == space and model.observation_space.dtype == space.dtype
    assert set(model.discretized_observation_space.spaces) == {"state", "cell"}
    assert model.policy.observation_space == model.discretized_observation_space
    assert model.env_id == ("MazeEnv-v0" if "built-in" in kind else "CartPole-v1" if "vector" in kind else "MountainCar-v0")
    model.learn(100)
    model.save(tmp_path / "model")
    loaded = type(model).load(tmp_path / "model")
    assert loaded.observation_space == space and loaded.env_id == model.env_id
    assert loaded.discretized_observation_space == model.discretized_observation_space
    model.set_env(model.get_env())
    assert model.observation_space == space


@pytest.mark.parametrize("env_id", BUILT_IN)
def test_predict_shapes_and_evaluate(algo, env_id):
    """predict takes single and batched continuous states and discretized pairs; evaluate_policy runs."""
    model = algo(env_id, seed=0)
    model.learn(500)
    d = model.observation_space.shape[0]
    single, _ = model.predict(np.zeros(d), deterministic=True)
    assert single.shape == ()
    batch, _ = model.predict(np.zeros((5, d)), deterministic=True)
    assert batch.shape == (5,)
    obs = model.get_env().reset()
    from_pairs, _ = model.predict(obs, deterministic=True)
    assert from_pairs.shape == (1,)
    assert from_pairs[0] == model.predict(obs["state"][0], deterministic=True)[0]
    with pytest.raises(ValueError, match="shape"):
        model.predict(np.zeros(d + 1))
    env = Monitor(gym.make(env_id, max_episode_steps=30))
    mean_reward, _ = evaluate_policy(model, env, n_eval_episodes=2)
    assert np.isfinite(mean_reward)
    mean_reward, _ = evaluate_policy(model, model.get_env(), n_eval_episodes=1)
    assert np.isfinite(mean_reward)


@pytest.mark.parametrize("env_id", BUILT_IN)
def test_save_load_exact(algo, env_id, tmp_path):
    """save/load restores every learned array bit-exactly; greedy predictions agree; learning goes on."""
    model = algo(env_id, seed=1)
    model.learn(3000)
    model.save(tmp_path / "model")
    loaded = algo.load(tmp_path / "model", env=env_id)
    assert same_arrays(model.get_parameters(), loaded.get_parameters())
    states = np.random.default_rng(0).uniform(model.grid.low, model.grid.high, size=(200, model.grid.n_dims))
    assert np.array_equal(model.predict(states, deterministic=True)[0], loaded.predict(states, deterministic=True)[0])
    before = loaded.q_table.copy()
    loaded.learn(500)
    assert loaded.num_timesteps == 500
    assert not np.array_equal(before, loaded.q_table)
    no_env = algo.load(tmp_path / "model.zip")
    assert no_env.get_env() is None
    assert same_arrays(model.get_parameters(), no_env.get_parameters())


def test_set_parameters_roundtrip(algo):
    """get_parameters()/set_parameters() move the learned arrays between models exactly."""
    trained = algo("MazeEnv-v0", seed=0)
    trained.learn(1000)
    fresh = algo("MazeEnv-v0", seed=5)
    fresh.set_parameters(trained.get_parameters())
    assert same_arrays(trained.get_parameters(), fresh.get_parameters())


def test_damaged_files_are_refused(algo, tmp_path):
    """Truncated, bit-flipped and foreign files raise DamagedModelFileError instead of loading half-way."""
    model = algo("MazeEnv-v0", seed=0)
    model.learn(500)
    path = tmp_path / "model.zip"
    model.save(path)
    raw = path.read_bytes()
    (tmp_path / "truncated.zip").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(DamagedModelFileError):
        algo.load(tmp_path / "truncated.zip")
    # Flip bytes inside the largest stored array: the zip CRC must catch it.
    with zipfile.ZipFile(path) as archive:
        info = max((i for i in archive.infolist() if i.filename.startswith("arrays/")), key=lambda i: i.compress_size)
    flipped = bytearray(raw)
    start = info.header_offset + 30 + len(info.filename) + len(info.extra) + info.compress_size // 2
    for k in range(start, start + 8):
        flipped[k] ^= 0xFF
    (tmp_path / "flipped.zip").write_bytes(bytes(flipped))
    with pytest.raises(DamagedModelFileError):
        algo.load(tmp_path / "flipped.zip")
    (tmp_path / "garbage.zip").write_bytes(b"not a zip file at all")
    with pytest.raises(DamagedModelFileError):
        algo.load(tmp_path / "garbage.zip")
    with pytest.raises(FileNotFoundError):
        algo.load(tmp_path / "missing.zip")


def test_foreign_model_file_is_refused(algo, tmp_path):
    """A file saved by another algorithm class is refused with a message naming both."""
    from sb3_ertsq import QLearning

    other = QLearning if algo is not QLearning else __import__("stable_baselines3").DQN
    if other is QLearning:
        QLearning("MazeEnv-v0", seed=0).save(tmp_path / "other.zip")
    else:
        other("MlpPolicy", "CartPole-v1").save(tmp_path / "other.zip")
    with pytest.raises(DamagedModelFileError, match=algo.__name__):
        algo.load(tmp_path / "other.zip")


def test_save_to_file_object(algo):
    """save/load also work with in-memory file objects."""
    model = algo("MazeEnv-v0", seed=0)
    model.learn(300)
    buffer = io.BytesIO()
    model.save(buffer)
    buffer.seek(0)
    assert same_arrays(model.get_parameters(), algo.load(buffer).get_parameters())


@pytest.mark.parametrize("make_env", [lambda: "MazeEnv-v0", lambda: make_vec_env("MountainCarEnv-v0", n_envs=2, seed=4)])
def test_same_seed_same_run(algo, make_env):
    """The same seed gives a bit-identical Q-table, learner state and episode sequence."""
    runs = []
    for _ in range(2):
        model = algo("TabularPolicy", make_env(), seed=7)
        model.learn(4000, log_interval=None)
        runs.append((model.get_parameters(), [(e["r"], e["l"]) for e in model.ep_info_buffer]))
    assert same_arrays(runs[0][0], runs[1][0])
    assert runs[0][1] == runs[1][1]


@pytest.mark.parametrize("make_env", [lambda: "MazeEnv-v0", lambda: make_vec_env("MountainCarEnv-v0", n_envs=2, seed=4)])
def test_continuing_equals_one_call(algo, make_env):
    """learn(a) then learn(b, reset_num_timesteps=False) is learn(a + b), bit for bit (the pending actions carry over)."""
    runs = []
    for budgets in ((6000,), (2000, 4000), (1000, 3000, 2000)):
        model = algo("TabularPolicy", make_env(), seed=7)
        for i, budget in enumerate(budgets):
            model.learn(budget, reset_num_timesteps=i == 0, log_interval=None)
        runs.append((model.get_parameters(), [(e["r"], e["l"]) for e in model.ep_info_buffer], model.num_timesteps))
    for other in runs[1:]:
        assert same_arrays(runs[0][0], other[0])
        assert runs[0][1:] == other[1:]


def test_a_new_env_drops_the_carried_over_actions(algo):
    """The carried-over actions belong to the old env's observation: set_env drops them."""
    model = algo("MazeEnv-v0", seed=3)
    model.learn(500)
    assert model._pending_actions is not None and model._pending_actions[0] is model._last_obs
    model.set_env("MazeEnv-v0")
    assert model._pending_actions is None


def test_set_env_and_get_env(algo):
    """set_env accepts a compatible env (discretized with the model's grid) and refuses another grid.

    A gymnasium env takes the fast path (GymVecEnv); a DummyVecEnv the user built is used as it is.
    """
    model = algo("MazeEnv-v0", seed=0)
    model.set_env(gym.make("MazeEnv-v0"))
    assert isinstance(model.get_env(), GymVecEnv)
    model.learn(100)
    model.set_env(
        make_vec_env("MazeEnv-v0", wrapper_class=__import__("sb3_ertsq").DiscretizeObservation, wrapper_kwargs={"bins": 60})
    )
    assert isinstance(model.get_env(), DummyVecEnv)
    model.learn(100)
    with pytest.raises(ValueError):
        model.set_env(
            make_vec_env("MazeEnv-v0", wrapper_class=__import__("sb3_ertsq").DiscretizeObservation, wrapper_kwargs={"bins": 7})
        )


def test_atomic_save_keeps_previous_file(algo, tmp_path, monkeypatch):
    """A save that dies half-way leaves the previous file intact and loadable."""
    model = algo("MazeEnv-v0", seed=0)
    model.learn(300)
    path = tmp_path / "model.zip"
    model.save(path)
    original = path.read_bytes()
    written = []

    def dies_after_two_arrays(*args, **kwargs):
        if len(written) == 2:
            raise RuntimeError("crash while writing")
        written.append(args)
        return np.lib.format.write_array(args[0], args[1])

    # the write fails half-way through the arrays
    monkeypatch.setattr(model_file.np, "save", dies_after_two_arrays)
    with pytest.raises(RuntimeError, match="crash while writing"):
        model.save(path)
    monkeypatch.undo()
    assert path.read_bytes() == original
    assert [p.name for p in Path(tmp_path).iterdir()] == ["model.zip"]
    algo.load(path)


def test_tensorboard_files(algo, tmp_path):
    """With tensorboard_log, the event file holds SB3's rollout and time curves."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    model = algo("MountainCarEnv-v0", seed=0, tensorboard_log=str(tmp_path))
    model.learn(8000, log_interval=1, tb_log_name="tb")
    run_dirs = list(tmp_path.glob("tb_*"))
    assert len(run_dirs) == 1
    events = EventAccumulator(str(run_dirs[0]))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    assert {"rollout/ep_len_mean", "rollout/ep_rew_mean", "time/fps", "train/td_error"} <= tags
    lengths = events.Scalars("rollout/ep_len_mean")
    assert len(lengths) >= 3
    assert [s.step for s in lengths] == sorted({s.step for s in lengths})
    assert all(np.isfinite(s.value) for s in lengths)


@pytest.mark.parametrize(
    ("kwargs", "error", "name"),
    [
        ({"learning_rate": 0.0}, ValueError, "learning_rate"),
        ({"learning_rate": "0.1"}, TypeError, "learning_rate"),
        ({"learning_rate": lambda progress: 2.0}, ValueError, "learning_rate"),
        ({"exploration_rate": lambda progress: progress - 0.5}, ValueError, "exploration_rate"),
        ({"exploration_fraction": 0.0}, ValueError, "exploration_fraction"),
        ({"exploration_fraction": 0.1, "exploration_initial_eps": 1.5}, ValueError, "exploration_initial_eps"),
        ({"exploration_fraction": 0.1, "exploration_final_eps": -1}, ValueError, "exploration_final_eps"),
        ({"gamma": 1.5}, ValueError, "gamma"),
        ({"exploration_rate": -0.1}, ValueError, "exploration_rate"),
        ({"exploration_rate": "0.1"}, TypeError, "exploration_rate"),
        ({"bins": 0}, ValueError, "bins"),
        ({"bins": [10, 10, 10]}, ValueError, "bins"),
        ({"bins": 2.5}, TypeError, "bins"),
        ({"policy": "MlpPolicy"}, ValueError, "policy"),
        ({"stats_window_size": 0}, ValueError, "stats_window_size"),
        ({"verbose": -1}, ValueError, "verbose"),
        ({"seed": "zero"}, TypeError, "seed"),
        ({"policy_kwargs": {"net_arch": [64]}}, ValueError, "policy_kwargs"),
        ({"tensorboard_log": 5}, TypeError, "tensorboard_log"),
    ],
)
def test_bad_arguments_are_named(algo, kwargs, error, name):
    """A bad constructor argument raises an error that names it."""
    kwargs = dict(kwargs)
    policy = kwargs.pop("policy", "TabularPolicy")
    with pytest.raises(error, match=name):
        algo(policy, "MazeEnv-v0", **kwargs)


def test_algorithm_specific_bad_arguments():
    """Each algorithm's own hyperparameters are validated with the parameter's name in the message."""
    from sb3_ertsq import ERTSQ, DynaQ, ERQLearning, TreeDynaQ

    cases = [
        (DynaQ, {"planning_steps": -1}, "planning_steps"),
        (ERQLearning, {"buffer_size": 0}, "buffer_size"),
        (ERQLearning, {"replacement": "oldest"}, "replacement"),
        (TreeDynaQ, {"split_rule": "gini"}, "split_rule"),
        (TreeDynaQ, {"sample_threshold": 2.5}, "sample_threshold"),
        (TreeDynaQ, {"state_variance_threshold": -1.0}, "state_variance_threshold"),
        (ERTSQ, {"exploration_weight": 1.5}, "exploration_weight"),
        (ERTSQ, {"unvisited_count": 1.0}, "unvisited_count"),
        (ERTSQ, {"model_memory": 0}, "model_memory"),
    ]
    for cls, kwargs, name in cases:
        with pytest.raises((ValueError, TypeError), match=name):
            cls("MazeEnv-v0", **kwargs)


def test_one_set_of_defaults():
    """Every class has the same defaults for the parameters they share (docs/algorithms.md)."""
    import inspect

    import sb3_ertsq

    shared: dict[str, set] = {}
    for name in ("QLearning", "ERQLearning", "DynaQ", "TreeDynaQ", "ERTSQ"):
        for parameter in inspect.signature(getattr(sb3_ertsq, name).__init__).parameters.values():
            if parameter.default is not inspect.Parameter.empty:
                shared.setdefault(parameter.name, set()).add(repr(parameter.default))
    different = {name: values for name, values in shared.items() if len(values) > 1}
    assert different == {}
    assert shared["learning_rate"] == {"0.5"} and shared["gamma"] == {"0.99"} and shared["exploration_rate"] == {"0.1"}


def test_the_paper_settings_are_one_step_away():
    from sb3_ertsq import ERTSQ
    from sb3_ertsq.experiment import paper_hyperparams

    settings = paper_hyperparams("ertsq", "MazeEnv-v0")
    model = ERTSQ("MazeEnv-v0", **settings)
    assert (model.beta, model.gamma, model.epsilon, model.planning_steps) == (0.9, 0.85, 0.3, 15)
    assert model.state_variance_units == "cells" and model.terminal_variance_threshold is None
