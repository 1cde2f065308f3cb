"""The native VecEnv: same trajectories as the single envs, SB3's VecEnv semantics, the step_transitions buffers."""

from __future__ import annotations

import pickle
import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from sb3_ertsq.envs import register_envs
from sb3_ertsq.envs.maze import MAZE_STARTS
from sb3_ertsq.representation.discretize import DiscretizeObservation
from sb3_ertsq.representation.uniform_grid import UniformGrid
from sb3_ertsq.vec_env.native import NATIVE_VEC_ENVS, MazeVecEnv, MountainCarVecEnv, NativeVecEnv
from sb3_ertsq.vec_env.transitions import TransitionSource

register_envs()

VEC_CLASSES = [MountainCarVecEnv, MazeVecEnv]


def corner_of(state: np.ndarray) -> int:
    return int(np.flatnonzero((MAZE_STARTS == state).all(axis=1))[0])


def bang_bang(states: np.ndarray) -> np.ndarray:
    """Mountain-car actions pushing along the velocity (reaches the goal in about 120 steps)."""
    return np.where(states[:, 1] >= 0, 2, 0).astype(np.int64)


@pytest.mark.parametrize(("vec_class", "max_steps"), [(MountainCarVecEnv, 300), (MazeVecEnv, 40)])
def test_native_equals_single_env_step_for_step(vec_class: type[NativeVecEnv], max_steps: int) -> None:
    """Each copy follows gym.make(id) exactly (obs, cell, reward, terminated, truncated) from the same starts."""
    n, rng = 3, np.random.default_rng(0)
    venv = vec_class(n_envs=n, seed=1, max_episode_steps=max_steps)
    singles = [gym.make(vec_class.env_id, max_episode_steps=max_steps) for _ in range(n)]
    obs = venv.reset()

    def restart(k: int, state: np.ndarray) -> None:
        options = {"corner": corner_of(state)} if vec_class is MazeVecEnv else None
        assert singles[k].reset(options=options)[0].tolist() == state.tolist()

    for k in range(n):
        restart(k, obs["state"][k])
    n_ended = 0
    for _ in range(1200):
        # Mountain car: mostly the bang-bang policy, so that some episodes terminate and others truncate.
        actions = rng.integers(0, venv.action_space.n, size=n)
        if vec_class is MountainCarVecEnv and rng.random() < 0.9:
            actions = bang_bang(obs["state"])
        obs, rewards, dones, infos = venv.step(actions)
        for k in range(n):
            single_obs, reward, terminated, truncated, _ = singles[k].step(int(actions[k]))
            assert rewards[k] == reward and dones[k] == (terminated or truncated)
            if dones[k]:
                n_ended += 1
                terminal = infos[k]["terminal_observation"]
                assert terminal["state"].tolist() == single_obs.tolist()
                assert terminal["cell"] == venv.grid.cell(single_obs)
                assert infos[k]["TimeLimit.truncated"] == (truncated and not terminated)
                restart(k, obs["state"][k])
            else:
                assert obs["state"][k].tolist() == single_obs.tolist()
        assert obs["cell"].tolist() == venv.grid.cells(obs["state"]).tolist()
    assert n_ended > 3 * n


def test_mountain_car_equals_dummy_vec_env_with_monitor() -> None:
    """Observations, rewards, dones and infos equal DummyVecEnv(DiscretizeObservation(Monitor(TimeLimit))) but "t"."""
    n, max_steps = 2, 150
    venv = MountainCarVecEnv(n_envs=n, max_episode_steps=max_steps)
    dummy = DummyVecEnv(
        [
            lambda: DiscretizeObservation(Monitor(gym.make("MountainCarEnv-v0", max_episode_steps=max_steps)), bins=[40, 40])
            for _ in range(n)
        ]
    )
    obs, reference_obs = venv.reset(), dummy.reset()
    rng = np.random.default_rng(1)
    for step in range(1000):
        actions = bang_bang(obs["state"]) if step % 500 < 350 else rng.integers(0, 3, size=n)
        obs, rewards, dones, infos = venv.step(actions)
        reference_obs, reference_rewards, reference_dones, reference_infos = dummy.step(actions)
        assert obs["state"].tolist() == reference_obs["state"].tolist()
        assert obs["cell"].tolist() == reference_obs["cell"].tolist()
        assert rewards.tolist() == reference_rewards.tolist() and dones.tolist() == reference_dones.tolist()
        for info, reference in zip(infos, reference_infos, strict=True):
            assert list(info) == list(reference)
            if "episode" in info:
                assert {**info["episode"], "t": 0} == {**reference["episode"], "t": 0}
                assert isinstance(info["episode"]["t"], float) and info["episode"]["t"] >= 0
                assert info["TimeLimit.truncated"] == reference["TimeLimit.truncated"]
                np.testing.assert_array_equal(
                    info["terminal_observation"]["state"], reference["terminal_observation"]["state"]
                )
                assert info["terminal_observation"]["cell"] == reference["terminal_observation"]["cell"]
            else:
                assert info == reference == {"TimeLimit.truncated": False}


def test_monitor_infos_sum_the_episode() -> None:
    """An ended copy's "episode" holds the rounded return and the length of exactly that episode."""
    venv = MazeVecEnv(n_envs=2, seed=0, max_episode_steps=25)
    venv.reset()
    rng = np.random.default_rng(2)
    returns, lengths, episodes = np.zeros(2), np.zeros(2, dtype=int), 0
    for _ in range(200):
        _, rewards, dones, infos = venv.step(rng.integers(0, 4, size=2))
        returns += rewards
        lengths += 1
        for k in np.flatnonzero(dones):
            episode = infos[k]["episode"]
            assert episode["r"] == round(returns[k], 6) and episode["l"] == lengths[k] <= 25
            assert isinstance(episode["l"], int) and round(episode["t"], 6) == episode["t"]
            assert infos[k]["TimeLimit.truncated"] == (lengths[k] == 25 and rewards[k] != 100.0)
            returns[k], lengths[k], episodes = 0.0, 0, episodes + 1
    assert episodes >= 16


def test_step_transitions_buffers_on_ordinary_steps() -> None:
    """Without an episode end: next == reset buffers, terminated False, infos n empty dicts (rebuilt once touched)."""
    venv = MazeVecEnv(n_envs=3, seed=0)
    assert isinstance(venv, TransitionSource) and isinstance(venv, VecEnv)
    venv.reset()
    assert venv.step_transitions(np.array([0, 1, 2], dtype=np.int64)) == 0
    np.testing.assert_array_equal(venv.next_state, venv.reset_state)
    np.testing.assert_array_equal(venv.next_cell, venv.reset_cell)
    assert venv.next_cell.tolist() == venv.grid.cells(venv.next_state).tolist()
    assert not venv.terminated.any() and not venv.dones.any()
    assert venv.infos == [{}, {}, {}] and len({id(info) for info in venv.infos}) == 3
    actions = np.array([0, 1, 2], dtype=np.int64)
    first = venv.infos
    venv.step_transitions(actions)
    assert venv.infos is first  # reused while untouched
    for touch in (lambda infos: infos[1].update(seen=True), lambda infos: infos.append({})):
        touch(first)
        venv.step_transitions(actions)
        assert venv.infos is not first and venv.infos == [{}, {}, {}]
        first = venv.infos
    _, _, _, infos = venv.step(actions)
    assert infos == [{"TimeLimit.truncated": False}] * 3 and infos is not venv.infos and venv.infos == [{}, {}, {}]
    for buffer, dtype, shape in [
        ("next_state", np.float64, (3, 2)),
        ("reset_state", np.float64, (3, 2)),
        ("next_cell", np.int64, (3,)),
        ("reset_cell", np.int64, (3,)),
        ("rewards", np.float64, (3,)),
        ("terminated", np.bool_, (3,)),
        ("dones", np.bool_, (3,)),
    ]:
        array = getattr(venv, buffer)
        assert array.dtype == dtype and array.shape == shape and array.flags.c_contiguous


def test_step_transitions_buffers_at_episode_ends() -> None:
    """At an episode end next_* hold the terminal observation and reset_* the new start; terminated only at the goal."""
    venv = MountainCarVecEnv(n_envs=2, max_episode_steps=1000)
    venv.reset()
    # copy 0 drives to the goal, copy 1 idles until its time limit
    for _ in range(1000):
        actions = bang_bang(venv.reset_state)
        actions[1] = 1
        n_done = venv.step_transitions(actions)
        if venv.dones[0]:
            break
    assert n_done == 1 and venv.dones.tolist() == [True, False] and venv.terminated.tolist() == [True, False]
    assert venv.rewards[0] == 1.0 and venv.next_state[0, 0] == 0.5
    assert venv.reset_state[0].tolist() == [-0.5, 0.0] and venv.reset_cell[0] == venv.grid.cell([-0.5, 0.0])
    assert venv.next_cell[0] == venv.grid.cell(venv.next_state[0])
    episode_length = venv.infos[0]["episode"]["l"]
    assert venv.infos[0]["episode"]["r"] == -(episode_length - 1) + 1.0 and venv.infos[1] == {}
    assert venv.infos[0]["terminal_observation"]["state"].tolist() == venv.next_state[0].tolist()
    for _ in range(1000 - episode_length - 1):
        assert venv.step_transitions(np.array([1, 1], dtype=np.int64)) == 0
    assert venv.step_transitions(np.array([1, 1], dtype=np.int64)) == 1
    assert venv.dones.tolist() == [False, True] and not venv.terminated.any()
    assert venv.infos[1]["TimeLimit.truncated"] is True and venv.infos[1]["episode"]["l"] == 1000
    assert venv.reset_state[1].tolist() == [-0.5, 0.0] and venv.next_state[1].tolist() != [-0.5, 0.0]


def test_step_and_step_transitions_mix_consistently() -> None:
    """Alternating step() and step_transitions() gives the same trajectory and episode statistics as step() alone."""
    runs = []
    for mixed in (False, True):
        venv = MazeVecEnv(n_envs=2, seed=4, max_episode_steps=30)
        venv.reset()
        rng = np.random.default_rng(5)
        trace: list[Any] = []
        for t in range(300):
            actions = rng.integers(0, 4, size=2)
            if mixed and t % 2:
                venv.step_transitions(actions)
                trace.append(
                    (
                        venv.reset_state.tolist(),
                        venv.rewards.tolist(),
                        venv.dones.tolist(),
                        [info.get("episode", {}).get("l") for info in venv.infos],
                    )
                )
            else:
                obs, rewards, dones, infos = venv.step(actions)
                trace.append(
                    (
                        obs["state"].tolist(),
                        rewards.tolist(),
                        dones.tolist(),
                        [info.get("episode", {}).get("l") for info in infos],
                    )
                )
        runs.append(trace)
    assert runs[0] == runs[1]


def corner_sequence(venv: MazeVecEnv, n_episodes: int) -> list[list[int]]:
    obs = venv.reset()
    corners = [[corner_of(state) for state in obs["state"]]]
    for _ in range(n_episodes):
        obs, _, dones, _ = venv.step(np.zeros(venv.num_envs, dtype=np.int64))
        assert dones.all()
        corners.append([corner_of(state) for state in obs["state"]])
    return corners


def test_seeding_gives_identical_corner_sequences() -> None:
    """Equal seeds (constructor or seed() before reset) give equal corner sequences; copy k uses seed + k."""
    first = corner_sequence(MazeVecEnv(n_envs=2, seed=7, max_episode_steps=1), 100)
    assert first == corner_sequence(MazeVecEnv(n_envs=2, seed=7, max_episode_steps=1), 100)
    reseeded = MazeVecEnv(n_envs=2, seed=123, max_episode_steps=1)
    assert reseeded.seed(7) == [7, 8]
    assert corner_sequence(reseeded, 100) == first
    assert corner_sequence(reseeded, 100) != first  # seeds apply to one reset only
    copy1 = corner_sequence(MazeVecEnv(n_envs=1, seed=8, max_episode_steps=1), 100)
    assert [row[1] for row in first] == [row[0] for row in copy1]
    assert first != corner_sequence(MazeVecEnv(n_envs=2, seed=9, max_episode_steps=1), 100)
    assert {c for row in first for c in row} == {0, 1, 2, 3}


def test_reset_options_pick_maze_corners() -> None:
    """set_options({"corner": k}) starts the next reset at corner k; mountain car refuses options."""
    venv = MazeVecEnv(n_envs=2, seed=0)
    venv.set_options([{"corner": 3}, {"corner": 1}])
    assert venv.reset()["state"].tolist() == [MAZE_STARTS[3].tolist(), MAZE_STARTS[1].tolist()]
    venv.set_options({"corner": 9})
    with pytest.raises(ValueError, match="corner"):
        venv.reset()
    car = MountainCarVecEnv()
    car.set_options({"low": 0.0})
    with pytest.raises(ValueError, match="no reset options"):
        car.reset()


@pytest.mark.parametrize("vec_class", VEC_CLASSES)
@pytest.mark.parametrize(
    ("actions", "error", "named"),
    [
        (np.array([0.0, 1.0]), TypeError, "float64"),
        (np.array(["a", "b"]), TypeError, "<U1"),
        (None, TypeError, "None"),
        (np.array([0]), ValueError, "shape (2,)"),
        (np.array([[0, 1]]), ValueError, "shape (2,)"),
        (np.array([0, 7]), ValueError, "invalid action 7 for env copy 1"),
        (np.array([-1, 0]), ValueError, "invalid action -1"),
        (np.array([True, False]), TypeError, "bool"),
    ],
)
def test_step_rejects_bad_actions(vec_class: type[NativeVecEnv], actions: Any, error: type[Exception], named: str) -> None:
    """step() raises an error naming the bad action and the action space, and leaves the copies untouched."""
    venv = vec_class(n_envs=2, seed=0)
    before = venv.reset()
    with pytest.raises(error) as raised:
        venv.step(actions)
    assert named in str(raised.value) and str(venv.action_space) in str(raised.value)
    assert venv.reset_state.tolist() == before["state"].tolist()


def test_stepping_before_reset_or_wait_before_async_raises() -> None:
    """step before reset() and step_wait() without step_async() raise RuntimeError."""
    venv = MazeVecEnv()
    with pytest.raises(RuntimeError, match="reset"):
        venv.step(np.array([0]))
    with pytest.raises(RuntimeError, match="reset"):
        venv.step_transitions(np.array([0], dtype=np.int64))
    venv.reset()
    with pytest.raises(RuntimeError, match="step_async"):
        venv.step_wait()


def test_spaces_default_grid_and_constructor_errors() -> None:
    """Spaces are the discretized Dict over the default 40x40 / 60x60 grids; bad constructor arguments are refused."""
    assert NATIVE_VEC_ENVS == {"MountainCarEnv-v0": MountainCarVecEnv, "MazeEnv-v0": MazeVecEnv}
    car, maze = MountainCarVecEnv(n_envs=2), MazeVecEnv(n_envs=2)
    assert car.grid.bins.tolist() == [40, 40] and maze.grid.bins.tolist() == [60, 60]
    assert car.observation_space["cell"].n == 1600 and maze.observation_space["cell"].n == 3600
    assert car.action_space == gym.spaces.Discrete(3) and maze.action_space == gym.spaces.Discrete(4)
    for venv in (car, maze):
        obs = venv.reset()
        assert obs["state"].dtype == np.float64 and obs["cell"].dtype == np.int64
        assert all(venv.observation_space.contains({"state": obs["state"][k], "cell": obs["cell"][k]}) for k in range(2))
    coarse = MazeVecEnv(grid=UniformGrid(10, [0, 0], [300, 300]))
    assert coarse.reset()["cell"].tolist() == [coarse.grid.cell(coarse.reset_state[0])]
    for kwargs, error in [
        ({"n_envs": 0}, ValueError),
        ({"n_envs": "2"}, TypeError),
        ({"grid": (60, 60)}, TypeError),
        ({"grid": UniformGrid(5, [0], [1])}, ValueError),
        ({"seed": 1.5}, TypeError),
        ({"max_episode_steps": 0}, ValueError),
    ]:
        with pytest.raises(error):
            MazeVecEnv(**kwargs)


def test_vec_env_api_attributes_methods_wrappers_and_images() -> None:
    """get_attr/set_attr/env_method reach per-copy mirrors; env_is_wrapped says Monitor; images come per copy."""
    venv = MazeVecEnv(n_envs=2, seed=0, render_mode="rgb_array")
    obs = venv.reset()
    venv.step(np.array([3, 0]))
    assert venv.get_attr("render_mode") == ["rgb_array", "rgb_array"]
    assert [state.tolist() for state in venv.get_attr("state")] == venv.reset_state.tolist()
    venv.set_attr("note", 5, indices=1)
    assert venv.get_attr("note", indices=[1]) == [5] and not venv.has_attr("note")
    with pytest.raises(ValueError, match="state"):
        venv.set_attr("state", obs["state"][0])
    with pytest.raises(ValueError, match="step"):
        venv.env_method("step", 0)
    assert venv.env_is_wrapped(Monitor) == [True, True] and venv.env_is_wrapped(gym.wrappers.TimeLimit) == [True, True]
    assert venv.env_is_wrapped(gym.wrappers.RecordEpisodeStatistics) == [False, False]
    images = venv.get_images()
    assert len(images) == 2 and all(image is not None and image.shape == (616, 616, 3) for image in images)
    assert venv.env_method("render", indices=0)[0].tolist() == images[0].tolist()
    tiled = venv.render()
    assert tiled is not None and tiled.shape == (616 * 2, 616, 3)
    assert venv.reset_infos == [{}, {}]
    venv.close()
    plain = MountainCarVecEnv()
    with pytest.warns(UserWarning, match="render"):
        assert plain.get_images() == [None]


class ConstantModel:
    """A stand-in for an SB3 model: always the same action."""

    def __init__(self, action: int) -> None:
        self.action = action

    def predict(
        self, observation: dict[str, np.ndarray], state: Any = None, episode_start: Any = None, deterministic: bool = False
    ) -> tuple[np.ndarray, None]:
        return np.full(len(observation["cell"]), self.action), None


def test_evaluate_policy_uses_monitor_episodes_without_warning() -> None:
    """SB3's evaluate_policy runs on the native VecEnv, trusts its Monitor infos and warns about nothing."""
    venv = MountainCarVecEnv(n_envs=2, max_episode_steps=20)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rewards, lengths = evaluate_policy(ConstantModel(1), venv, n_eval_episodes=4, return_episode_rewards=True)
    assert rewards == [-20.0] * 4 and lengths == [20] * 4


def test_pickle_round_trip_keeps_buffers_bound() -> None:
    """A pickled and restored VecEnv continues exactly like the original, its buffers still views of its state."""
    venv = MazeVecEnv(n_envs=2, seed=3, max_episode_steps=10)
    venv.reset()
    copy = pickle.loads(pickle.dumps(venv))
    rng = np.random.default_rng(0)
    for _ in range(40):
        actions = rng.integers(0, 4, size=2)
        a, b = venv.step(actions), copy.step(actions)
        assert a[0]["state"].tolist() == b[0]["state"].tolist() and a[1].tolist() == b[1].tolist()
        assert copy.reset_state.tolist() == b[0]["state"].tolist()
