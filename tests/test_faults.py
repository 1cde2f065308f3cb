"""Faults: bad input, crafted and damaged files, non-finite values, dead workers, signals, failed saves.

Every test has a hard watchdog (pytest-timeout's thread method: a hung test is killed, not waited for). What these
tests hold is listed in docs/reliability.md.
"""

from __future__ import annotations

import base64
import io
import json
import os
import random
import re
import shutil
import signal
import stat
import subprocess
import sys
import textwrap
import time
import zipfile
from pathlib import Path
from typing import Any

import cloudpickle
import gymnasium as gym
import numpy as np
import pytest
import torch as th
import yaml
from gymnasium import spaces
from model_files import data_of, members, rewrite, saved, with_data
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnvWrapper

from sb3_ertsq import ERTSQ, DamagedModelFileError, DynaQ, ERQLearning, NonFiniteValueError, QLearning, TreeDynaQ
from sb3_ertsq.cli import main as cli_main
from sb3_ertsq.common.model_file import LEGACY_PICKLED_KEYS
from sb3_ertsq.common.policies import TabularPolicy
from sb3_ertsq.representation.uniform_grid import UniformGrid
from sb3_ertsq.vec_env.env_util import make_discretized_vec_env
from sb3_ertsq.vec_env.native import MazeVecEnv

ALGORITHMS = [QLearning, ERQLearning, DynaQ, TreeDynaQ, ERTSQ]
DATA = Path(__file__).with_name("data")
# files written by sb3_ertsq 0.1 (SB3's layout, with pickled spaces)
LEGACY = {ERTSQ: DATA / "ertsq_maze_v0.1.zip", DynaQ: DATA / "dynaq_mountain_car_v0.1.zip"}
pytestmark = pytest.mark.timeout(300, method="thread")


# ---------------------------------------------------------------------------------------------------------------
# The design card's call
# ---------------------------------------------------------------------------------------------------------------


def test_the_design_card_call_learns_for_the_default_budget(capsys: pytest.CaptureFixture[str]) -> None:
    """``model = ERTSQ("MazeEnv-v0"); model.learn()`` works: 100 episodes at the maze's 5000-step limit, said so."""
    model = ERTSQ("MazeEnv-v0", verbose=1)
    model.learn()
    assert model.num_timesteps == 500_000
    out = capsys.readouterr().out
    assert "no total_timesteps given; learning for 500000 (100 episodes at the env's time limit of 5000)" in out
    assert QLearning("MountainCarEnv-v0").default_total_timesteps()[0] == 200_000
    assert (
        QLearning(
            gym.make("CartPole-v1"), bins=4, bounds=([-2.4, -3, -0.21, -3.5], [2.4, 3, 0.21, 3.5])
        ).default_total_timesteps()[0]
        == 50_000
    )


def test_learn_refuses_bad_budgets_and_log_intervals() -> None:
    """total_timesteps and log_interval are checked (log_interval=0 used to divide by zero)."""
    model = QLearning("MazeEnv-v0", seed=0)
    for kwargs, error in (
        ({"log_interval": 0}, ValueError),
        ({"total_timesteps": -1}, ValueError),
        ({"total_timesteps": 1.5}, TypeError),
    ):
        with pytest.raises(error, match=next(iter(kwargs))):
            model.learn(**{"total_timesteps": 10, **kwargs})


# ---------------------------------------------------------------------------------------------------------------
# Model files never run code
# ---------------------------------------------------------------------------------------------------------------


class Marker:
    """Unpickling this creates a file: a stand-in for the arbitrary code of a crafted model file."""

    def __init__(self, path: Path) -> None:
        self.path = str(path)

    def __reduce__(self) -> tuple[Any, ...]:
        return (Path.touch, (Path(self.path),))


def sb3_pickle(marker: Path) -> dict[str, str]:
    """A pickled entry as SB3 writes one into the ``data`` JSON."""
    return {":type:": "<class 'object'>", ":serialized:": base64.b64encode(cloudpickle.dumps(Marker(marker))).decode()}


@pytest.mark.parametrize("source", ["current", "legacy"])
def test_a_pickle_under_any_json_key_is_refused_unrun(tmp_path: Path, source: str) -> None:
    """A pickled payload under every key of ``data``, one nested key and a new key is refused; nothing runs."""
    marker = tmp_path / "ran"
    raw = saved(QLearning("MazeEnv-v0", seed=0).learn(300)) if source == "current" else LEGACY[ERTSQ].read_bytes()
    cls = QLearning if source == "current" else ERTSQ
    data = data_of(raw)
    # in a 0.1 file, the entries that SB3 pickled are rebuilt from the rest: never read, so a payload there is inert
    rebuilt = LEGACY_PICKLED_KEYS if source == "legacy" else set()
    crafted = [{**data, key: sb3_pickle(marker)} for key in data if key not in rebuilt]
    crafted.append({**data, "a_new_key": sb3_pickle(marker)})
    if source == "current":
        crafted.append({**data, "arguments": {**data["arguments"], "gamma": sb3_pickle(marker)}})
    assert len(crafted) > 8
    for content in crafted:
        with pytest.raises(DamagedModelFileError):
            cls.load(with_data(raw, content))
    for key in rebuilt & set(data):
        cls.load(with_data(raw, {**data, key: sb3_pickle(marker)}))
    assert not marker.exists()


def test_a_pickle_in_any_array_member_is_refused_unrun(tmp_path: Path) -> None:
    """Each .npy member replaced by a pickled object array, each .pth member of a 0.1 file by a torch pickle: refused."""
    marker = tmp_path / "ran"
    raw = saved(ERTSQ("MazeEnv-v0", seed=0).learn(300))
    payload = io.BytesIO()
    np.save(payload, np.array([Marker(marker)], dtype=object), allow_pickle=True)
    arrays = [name for name in members(raw) if name.endswith(".npy")]
    assert len(arrays) == 15
    for member in arrays:
        with pytest.raises(DamagedModelFileError, match="not a plain array"):
            ERTSQ.load(io.BytesIO(rewrite(raw, {member: payload.getvalue()})))
    torch_payload = io.BytesIO()
    th.save({"q_table": Marker(marker)}, torch_payload)
    legacy = LEGACY[ERTSQ].read_bytes()
    for member in ("policy.pth", "learner_state.pth"):
        with pytest.raises(DamagedModelFileError, match="refused without running"):
            ERTSQ.load(io.BytesIO(rewrite(legacy, {member: torch_payload.getvalue()})))
    # the policy alone: SB3's BasePolicy.load calls torch.load(weights_only=False)
    evil = tmp_path / "policy.pth"
    evil.write_bytes(torch_payload.getvalue())
    with pytest.raises(DamagedModelFileError):
        TabularPolicy.load(str(evil))
    assert not marker.exists()


@pytest.mark.parametrize("cls", [ERTSQ, DynaQ])
def test_files_of_version_0_1_load_and_convert(tmp_path: Path, cls: type) -> None:
    """A file that sb3_ertsq 0.1 wrote loads with its arrays, learns on, and saves in the current format."""
    model = cls.load(LEGACY[cls], env="MazeEnv-v0" if cls is ERTSQ else "MountainCarEnv-v0")
    assert model.num_timesteps == 2000 and np.any(model.q_table != 0)
    model.learn(500, reset_num_timesteps=False)
    model.save(tmp_path / "converted")
    assert "arrays/policy/q_table.npy" in members((tmp_path / "converted.zip").read_bytes())
    assert np.array_equal(cls.load(tmp_path / "converted").q_table, model.q_table)


def test_the_policy_saves_and_loads_without_pickles(tmp_path: Path) -> None:
    """TabularPolicy.save/load round-trip through JSON and arrays."""
    model = QLearning("MazeEnv-v0", seed=0).learn(500)
    model.policy.save(str(tmp_path / "policy.zip"))
    assert np.array_equal(TabularPolicy.load(str(tmp_path / "policy.zip")).q_table, model.q_table)


# ---------------------------------------------------------------------------------------------------------------
# Damaged files, values that a constructor refuses, envs that do not match
# ---------------------------------------------------------------------------------------------------------------


def test_every_kind_of_damage_raises_damaged_model_file_error(tmp_path: Path) -> None:
    """Bad JSON, a missing or extra member, wrong dtypes or shapes, NaN arrays, broken trees: DamagedModelFileError,
    with the reason first in the message."""
    raw = saved(ERTSQ("MazeEnv-v0", seed=0, model_memory=500, state_memory=1000).learn(1000))
    q_npy, rng_npy = io.BytesIO(), io.BytesIO()
    np.save(q_npy, np.full((3600, 4), np.nan))
    np.save(rng_npy, np.zeros(4, dtype=np.int32))
    tree_npy = io.BytesIO()
    node_int = np.load(io.BytesIO(zipfile.ZipFile(io.BytesIO(raw)).read("arrays/learner_state/tree_node_int.npy")))
    node_int[0, 0] = 10**6
    np.save(tree_npy, node_int)
    cases = {
        "bad JSON": rewrite(raw, {"data": b"{not json"}),
        "no data": rewrite(raw, {}).replace(b"data", b"dat_"),
        "format from the future": rewrite(raw, {"data": json.dumps({**data_of(raw), "format_version": 99}).encode()}),
        "an unknown member": rewrite(raw, {"arrays/other/x.npy": q_npy.getvalue()}),
        "an extra learner array": rewrite(raw, {"arrays/learner_state/x.npy": q_npy.getvalue()}),
        "NaN Q-table": rewrite(raw, {"arrays/policy/q_table.npy": q_npy.getvalue()}),
        "wrong dtype": rewrite(raw, {"arrays/learner_state/rng_state.npy": rng_npy.getvalue()}),
        "broken tree": rewrite(raw, {"arrays/learner_state/tree_node_int.npy": tree_npy.getvalue()}),
        "truncated array": rewrite(raw, {"arrays/learner_state/stats.npy": b"\x93NUMPY\x01\x00"}),
        "not a zip": b"PK\x03\x04 nothing",
        "empty": b"",
    }
    for what, content in cases.items():
        with pytest.raises(DamagedModelFileError) as caught:
            ERTSQ.load(io.BytesIO(content))
        assert "Traceback" not in str(caught.value), what
    with pytest.raises(DamagedModelFileError, match=r"tree arrays: node 0: child indices"):
        ERTSQ.load(io.BytesIO(cases["broken tree"]))
    with pytest.raises(DamagedModelFileError, match="the Q-table holds non-finite values"):
        ERTSQ.load(io.BytesIO(cases["NaN Q-table"]))


def central_directory_patched(raw: bytes, member: str, offset: int, value: bytes) -> bytes:
    """``raw`` with bytes of ``member``'s central-directory record overwritten (a zip header that lies)."""
    name = member.encode()
    start = raw.index(b"PK\x01\x02")
    while raw[start + 46 : start + 46 + len(name)] != name:
        start = raw.index(b"PK\x01\x02", start + 4)
    return raw[: start + offset] + value + raw[start + offset + len(value) :]


def test_reading_is_bounded_before_anything_is_inflated(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """What a file makes load() allocate is checked from its headers first: a JSON bomb, a deeply nested JSON, an
    .npy whose header declares more (or less) than it holds, an unexpected member, an encrypted member, an unusual
    compression method, and arrays larger than the machine's memory are all refused, unread."""
    import sb3_ertsq.common.model_file as model_file

    raw = saved(ERTSQ("MazeEnv-v0", seed=0, model_memory=500, state_memory=1000).learn(300))
    huge_npy = io.BytesIO()
    np.lib.format.write_array_header_1_0(huge_npy, {"descr": "<f8", "fortran_order": False, "shape": (10**12,)})
    lzma = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(raw)) as source, zipfile.ZipFile(lzma, "w") as target:
        for name in source.namelist():
            target.writestr(name, source.read(name), compress_type=zipfile.ZIP_LZMA if name.endswith("q_table.npy") else None)
    bomb = io.BytesIO()
    with zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as target:
        target.writestr("data", b'{"format": "' + b" " * (20 * 2**20) + b'"}')
    cases = {
        "inflates to": bomb.getvalue(),
        "nested too deep": rewrite(raw, {"data": b"[" * 100_000 + b"]" * 100_000}),
        "nested deeper than 32": rewrite(raw, {"data": b'{"format": ' + b"[" * 40 + b"]" * 40 + b"}"}),
        r"declares a \[1000000000000\] float64 array": rewrite(raw, {"arrays/policy/q_table.npy": huge_npy.getvalue() + b"x"}),
        "unexpected member 'notes.txt'": rewrite(raw, {"notes.txt": b"hello"}),
        "is encrypted": central_directory_patched(raw, "arrays/policy/q_table.npy", 8, b"\x01\x00"),
        "compression method 14": lzma.getvalue(),
        "compression method 99": central_directory_patched(raw, "arrays/policy/q_table.npy", 10, b"\x63\x00"),
    }
    for match, content in cases.items():
        with pytest.raises(DamagedModelFileError, match=match):
            ERTSQ.load(io.BytesIO(content))
    monkeypatch.setattr(model_file, "physical_memory", lambda: 50_000)
    with pytest.raises(DamagedModelFileError, match=r"its arrays inflate to .* more than this machine's"):
        ERTSQ.load(io.BytesIO(raw))


@pytest.mark.parametrize(
    ("path", "value", "named"),
    [
        (("counters",), [1], "training counters"),
        (("counters", "num_timesteps"), -3, "num_timesteps"),
        (("successes",), 5, "success statistics"),
        (("successes",), None, "success statistics"),
        (("successes",), [1, 0], "success statistics"),
        (("episodes",), [{"x": 1}], "episode statistics"),
        (("episodes",), ["r"], "episode statistics"),
        (("episodes",), [{"r": {"float": "nan"}, "l": 3}], "episode statistics"),
        (("progress_remaining",), 7, "progress remaining"),
        (("action_space", "n"), 10**30, "action_space|spaces"),
        (("observation_space", "spaces", "state", "shape"), [10**12], "spaces"),
        (("observation_space", "spaces", "state", "low"), 0.0, "spaces"),
        (("observation_space", "spaces", "cell"), None, "spaces"),
        (("env_observation_space", "shape"), [3], "env's observation space"),
        (("env_observation_space",), {"type": "Discrete", "n": 4}, "env's observation space"),
        (("env_observation_space", "type"), "Nope", "env's observation space"),
        (("env_id",), 7, "env_id"),
        (("env_id",), "", "env_id"),
        (("grid", "bins"), [10**400, 2], "grid"),
        (("arguments", "seed"), -1, "seed"),
    ],
)
def test_every_field_of_the_json_is_checked_before_use(path: tuple[str, ...], value: Any, named: str) -> None:
    """A file whose JSON holds a field of the wrong type or range is refused as damaged, naming the field (never an
    AttributeError, TypeError, OverflowError or a plain ValueError, and never a model that fails later in learn())."""
    raw = saved(QLearning("MazeEnv-v0", seed=0).learn(300))
    data = data_of(raw)
    parent = data
    for key in path[:-1]:
        parent = parent[key]
    parent[path[-1]] = value
    with pytest.raises(DamagedModelFileError, match=named):
        QLearning.load(with_data(raw, data))


def test_a_seed_numpy_cannot_take_is_refused_by_the_constructor() -> None:
    """SB3 seeds NumPy's global generator, which takes seeds in [0, 2**32 - 1] only: others are refused at once."""
    for seed in (-1, 2**32):
        with pytest.raises(ValueError, match=r"seed must lie in \[0, 2\*\*32 - 1\]"):
            QLearning("MazeEnv-v0", seed=seed)
    assert QLearning("MazeEnv-v0", seed=2**32 - 1).seed == 2**32 - 1


@pytest.mark.parametrize(
    ("name", "value", "cls"),
    [
        ("learning_rate", 50, QLearning),
        ("gamma", {"float": "nan"}, QLearning),
        ("planning_steps", -4, DynaQ),
        ("planning_steps", 10**9, ERTSQ),
        ("replacement", "newest", ERQLearning),
        ("max_leaves", 2.5, TreeDynaQ),
        ("seed", "zero", QLearning),
    ],
)
def test_saved_values_are_validated_as_the_constructor_does(name: str, value: Any, cls: type) -> None:
    """A file holding a value the constructor refuses is damaged, naming the value."""
    raw = saved(cls("MazeEnv-v0", seed=0).learn(200))
    data = data_of(raw)
    data["arguments"][name] = value
    with pytest.raises(DamagedModelFileError, match=name):
        cls.load(with_data(raw, data))


def test_load_overrides_are_validated_as_the_users_input() -> None:
    """load(path, learning_rate=5) is refused like QLearning(learning_rate=5): a ValueError, not a damaged file."""
    raw = saved(QLearning("MazeEnv-v0", seed=0).learn(200))
    with pytest.raises(ValueError, match="learning_rate must lie in") as caught:
        QLearning.load(io.BytesIO(raw), learning_rate=5)
    assert not isinstance(caught.value, DamagedModelFileError)
    assert QLearning.load(io.BytesIO(raw), learning_rate=0.5).learning_rate == 0.5


def test_an_env_that_does_not_match_is_named() -> None:
    """Loading with an env of other spaces or another grid says what differs (not 'damaged')."""
    raw = saved(QLearning("MountainCarEnv-v0", seed=0).learn(200))
    with pytest.raises(ValueError, match=r"the env's observation space .* does not match the model's") as caught:
        QLearning.load(io.BytesIO(raw), env="MazeEnv-v0")
    assert not isinstance(caught.value, DamagedModelFileError)
    maze_like = make_discretized_vec_env(gym.make("MazeEnv-v0"), grid=UniformGrid([40, 40], [-1.2, -0.07], [0.5, 0.07]))[0]
    with pytest.raises(ValueError, match="the env's"):
        QLearning.load(io.BytesIO(raw), env=maze_like)
    model = QLearning.load(io.BytesIO(raw))
    other_grid, _ = make_discretized_vec_env("MountainCarEnv-v0", bins=[20, 80])
    with pytest.raises(ValueError, match=r"discretizes with UniformGrid\(bins=\[20, 80\]"):
        model.set_env(other_grid)


def test_a_different_grid_with_the_same_cell_count_is_refused() -> None:
    """A tree-method file whose grid was changed to another of the same cell count is damaged when its tree measures
    Δi in grid cells (its tree disagrees; in range units the tree does not depend on the grid)."""
    raw = saved(TreeDynaQ("MountainCarEnv-v0", seed=0, state_variance_units="cells").learn(500))
    data = data_of(raw)
    data["grid"]["bins"] = [20, 80]
    with pytest.raises(DamagedModelFileError):
        TreeDynaQ.load(with_data(raw, data))


# ---------------------------------------------------------------------------------------------------------------
# Non-finite rewards, observations and updates
# ---------------------------------------------------------------------------------------------------------------


class Poisoned(gym.Env):
    """Rewards of 1 and observations in [0, 1]; at step ``at`` the reward or the observation is ``value``."""

    observation_space = spaces.Box(0.0, 1.0, shape=(2,), dtype=np.float64)
    action_space = spaces.Discrete(2)

    def __init__(self, at: int, where: str, value: float) -> None:
        self.at, self.where, self.value, self.t = at, where, value, 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        return np.array([0.5, 0.5]), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        self.t += 1
        observation, reward = np.array([0.25 + 0.5 * int(action), 0.5]), 1.0
        if self.t == self.at:
            if self.where == "reward":
                reward = self.value
            else:
                observation[1] = self.value
        return observation, reward, False, self.t % 50 == 0, {}


class Float64Rewards(VecEnvWrapper):
    """Hands rewards on as float64 (DummyVecEnv's are float32) and replaces the one at step ``at`` by ``value``."""

    def __init__(self, venv: Any, at: int, value: float) -> None:
        super().__init__(venv)
        self.at, self.value, self.t = at, value, 0

    def reset(self) -> Any:
        return self.venv.reset()

    def step_wait(self) -> Any:
        observation, rewards, dones, infos = self.venv.step_wait()
        self.t += 1
        rewards = rewards.astype(np.float64)
        if self.t == self.at:
            rewards[:] = self.value
        return observation, rewards, dones, infos


@pytest.mark.parametrize("cls", ALGORITHMS)
@pytest.mark.parametrize(
    ("where", "value", "what"),
    [
        ("reward", float("nan"), "a non-finite reward"),
        ("reward", float("inf"), "a non-finite reward"),
        ("observation", float("nan"), "a non-finite observation"),
        # finite, but their squares in the models' statistics (the tree's variances, the TD-error sums) overflow
        ("float64 reward", 1.7e308, r"beyond ±1e\+100"),
        ("reward", 1e155, r"beyond ±1e\+100"),
        ("observation", 1e200, r"beyond ±1e\+100"),
    ],
)
def test_a_non_finite_value_stops_learn_at_its_step_and_the_model_stays_sound(
    tmp_path: Path, cls: type, where: str, value: float, what: str
) -> None:
    """The step is refused with an error naming the env, the step and the value; the model saves and loads."""
    if where == "float64 reward":
        # float64 rewards: SB3's DummyVecEnv would round them to float32
        env: Any = Float64Rewards(DummyVecEnv([lambda: Poisoned(at=0, where="reward", value=0.0)]), at=120, value=value)
    else:
        env = Poisoned(at=120, where=where, value=value)
    model = cls(env, seed=0, bins=4, learning_rate=1.0, gamma=1.0)
    with pytest.raises(NonFiniteValueError, match=what) as caught:
        model.learn(1000)
    message = str(caught.value)
    assert "Poisoned" in message and "env copy 0" in message and "at timestep 120" in message
    assert np.all(np.isfinite(model.q_table))
    if "beyond" in what:
        assert f"{value:g}" in message
    model.save(tmp_path / "after")
    restored = cls.load(tmp_path / "after", env=Poisoned(at=10**9, where="reward", value=0.0))
    assert np.array_equal(restored.q_table, model.q_table)
    restored.learn(200)  # and it learns on


@pytest.mark.parametrize("cls", ALGORITHMS)
def test_an_update_that_would_overflow_q_is_refused(tmp_path: Path, cls: type) -> None:
    """Q at both ends of float64: eq. 3's step from -1.7e308 towards 1.7e308 overflows, and is refused unapplied."""
    model = cls(Poisoned(at=10**9, where="reward", value=0.0), seed=0, bins=4, learning_rate=0.5, gamma=1.0,
                initial_q_value=1.7e308)  # fmt: skip
    start = model.grid.cell(np.array([0.5, 0.5]))
    model.q_table[start] = -1.7e308
    with pytest.raises(NonFiniteValueError, match="would make Q non-finite") as caught:
        model.learn(100)
    assert "at timestep 1" in str(caught.value) and np.all(model.q_table[start] == -1.7e308)
    model.save(tmp_path / "after")
    assert np.array_equal(cls.load(tmp_path / "after").q_table, model.q_table)


def test_a_refused_step_changes_nothing() -> None:
    """The model's arrays after a refused step equal those after the step before it."""
    before = QLearning(Poisoned(at=10**9, where="reward", value=0.0), seed=0, bins=4).learn(119)
    after = QLearning(Poisoned(at=120, where="reward", value=float("nan")), seed=0, bins=4)
    with pytest.raises(NonFiniteValueError):
        after.learn(1000)
    assert np.array_equal(before.q_table, after.q_table)
    assert np.array_equal(before.learner_state.view("rng_state"), after.learner_state.view("rng_state"))


# ---------------------------------------------------------------------------------------------------------------
# Sizes and spaces
# ---------------------------------------------------------------------------------------------------------------


def test_sizes_are_checked_before_anything_is_allocated() -> None:
    """bins that overflow, and tables larger than the machine's memory, are refused naming what and how much."""
    with pytest.raises(ValueError, match="bins"):
        QLearning("MountainCarEnv-v0", bins=[2**62 + 1, 4])
    with pytest.raises(ValueError, match=r"bins \[1073741824, 1048576\] give 1125899906842624 cells"):
        UniformGrid([2**30, 2**20], [0, 0], [1, 1])
    with pytest.raises(ValueError, match=r"needs .* GB for its arrays but this machine has .* the Q-table"):
        QLearning("MountainCarEnv-v0", bins=[100_000, 100_000])
    with pytest.raises(ValueError, match=r"the tree model \(max_leaves=1000000000"):
        ERTSQ("MountainCarEnv-v0", max_leaves=10**9)
    with pytest.raises(ValueError, match=r"buffer_size=100000000000"):
        ERQLearning("MountainCarEnv-v0", buffer_size=10**11)


def test_discrete_spaces_not_starting_at_zero_are_refused() -> None:
    """Discrete(n, start=5) is refused with the way out (its start was silently ignored)."""

    class Shifted(Poisoned):
        action_space = spaces.Discrete(2, start=5)

    with pytest.raises(ValueError, match=r"starting at 0.*wrap the env in an ActionWrapper that adds 5"):
        QLearning(Shifted(at=0, where="reward", value=0.0))


# ---------------------------------------------------------------------------------------------------------------
# Ctrl-C and the observation after it
# ---------------------------------------------------------------------------------------------------------------

# Children get Python's own SIGINT handler, as a terminal's foreground job has it: a test run started in the background
# (`&`, nohup) would otherwise hand them SIGINT ignored, and a Ctrl-C could not stop anything.
INTERACTIVE_SIGINT = "import signal; signal.signal(signal.SIGINT, signal.default_int_handler)"

SIGNAL_CHILD = INTERACTIVE_SIGINT + textwrap.dedent(
    """
    import sys, sb3_ertsq
    model = getattr(sb3_ertsq, sys.argv[1])("MazeEnv-v0", seed=0)
    model.learn(1000)
    for _ in range(int(sys.argv[2])):
        print("learning", flush=True)
        try:
            model.learn(10**9, reset_num_timesteps=False)
        except KeyboardInterrupt:
            print("stopped", model.num_timesteps, flush=True)
    print("done", flush=True)
    """
)


@pytest.mark.slow
@pytest.mark.parametrize("cls", ALGORITHMS)
def test_every_ctrl_c_stops_learn_within_a_second(cls: type) -> None:
    """25 SIGINTs at random moments of learn(): each stops it within a second, and learning goes on after it."""
    rounds = 25
    child = subprocess.Popen(
        [sys.executable, "-c", SIGNAL_CHILD, cls.__name__, str(rounds)], stdout=subprocess.PIPE, text=True
    )
    assert child.stdout is not None
    jitter = random.Random(cls.__name__)
    delays = []
    try:
        for _ in range(rounds):
            assert child.stdout.readline().strip() == "learning"
            time.sleep(jitter.uniform(0.02, 0.4))
            sent = time.perf_counter()
            child.send_signal(signal.SIGINT)
            assert child.stdout.readline().startswith("stopped")
            delays.append(time.perf_counter() - sent)
        assert child.stdout.readline().strip() == "done"
        assert child.wait(timeout=30) == 0
    finally:
        child.kill()
        child.stdout.close()
    assert max(delays) < 1.0, delays


class InterruptAt(BaseCallback):
    """Raises KeyboardInterrupt (a Ctrl-C that reached Python code) at call ``at``."""

    def __init__(self, at: int) -> None:
        super().__init__()
        self.at = at

    def _on_step(self) -> bool:
        if self.n_calls == self.at:
            raise KeyboardInterrupt
        return True


@pytest.mark.parametrize("cls", [TreeDynaQ, ERTSQ])
def test_after_an_interrupted_learn_the_next_starts_where_the_env_is(cls: type) -> None:
    """The observation to act from matches the env after an interrupt: the tree gets no teleporting transition."""
    venv = MazeVecEnv(n_envs=1, seed=0)
    model = cls(venv, seed=0)
    for at in (137, 251, 89):
        with pytest.raises(KeyboardInterrupt):
            model.learn(10**9, callback=InterruptAt(at), reset_num_timesteps=False)
        assert np.array_equal(model._last_obs["state"], venv.reset_state)
    model.learn(500, reset_num_timesteps=False)
    moves = np.abs(model.tree_model.samples()["delta"]).max(axis=1)
    # a maze move is 5 (or 0 against a wall); a stale observation made a 275-unit move
    assert set(np.unique(moves)) <= {0.0, 5.0}


# ---------------------------------------------------------------------------------------------------------------
# SubprocVecEnv
# ---------------------------------------------------------------------------------------------------------------

SUBPROC_CHILD = textwrap.dedent(
    """
    import time, numpy as np, gymnasium as gym, sb3_ertsq
    from gymnasium import spaces
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import SubprocVecEnv

    class Breaks(gym.Env):
        observation_space = spaces.Box(0.0, 1.0, (1,), np.float64)
        action_space = spaces.Discrete(2)
        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed); self.t = 0; return np.array([0.5]), {}
        def step(self, action):
            self.t += 1
            if self.t == 30:
                raise RuntimeError("the simulator crashed")
            return np.array([0.5]), 0.0, False, False, {}

    if __name__ == "__main__":
        # a gymnasium env in workers: the constructor must not kill a worker looking for default_bins
        venv = make_vec_env("MountainCar-v0", n_envs=2, vec_env_cls=SubprocVecEnv, seed=0)
        model = sb3_ertsq.DynaQ("TabularPolicy", venv, planning_steps=2, bins=8).learn(600)
        model.set_env(model.get_env())
        model.save("subproc_model")
        other = make_vec_env("MountainCar-v0", n_envs=2, vec_env_cls=SubprocVecEnv, seed=1)
        sb3_ertsq.DynaQ.load("subproc_model", env=other).learn(400)
        print("loaded and learnt", flush=True)
        venv.close(); other.close()
        dying = SubprocVecEnv([lambda: Monitor(Breaks()) for _ in range(2)])
        try:
            sb3_ertsq.QLearning(dying, bins=4).learn(1000)
        except sb3_ertsq.vec_env.VecEnvWorkerError as error:
            print("worker error:", error, flush=True)
        start = time.perf_counter()
        dying.close()
        print(f"closed in {time.perf_counter() - start:.2f} s", flush=True)
    """
)


def test_subproc_vec_envs_of_gymnasium_envs_and_dead_workers(tmp_path: Path) -> None:
    """SubprocVecEnv of a gymnasium env trains, set_env(get_env()) and load with a new one work; a worker that dies
    is named with its exit code, and close() then returns at once instead of hanging."""
    script = tmp_path / "subproc_child.py"
    script.write_text(SUBPROC_CHILD)
    result = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=240)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "loaded and learnt" in result.stdout
    assert "worker error:" in result.stdout and "exit code 1" in result.stdout and "died while stepping" in result.stdout
    closed = float(result.stdout.split("closed in ")[1].split()[0])
    assert closed < 1.0
    assert "the simulator crashed" in result.stderr


# ---------------------------------------------------------------------------------------------------------------
# Saving: modes, links, leftovers
# ---------------------------------------------------------------------------------------------------------------


def test_saving_keeps_the_mode_replaces_links_and_cleans_up(tmp_path: Path) -> None:
    """An existing file keeps its mode, a new one gets 0o666 minus the umask, a link at the path is replaced by the
    file (the file it pointed to is left as it was: a planted link cannot redirect the write), and temporary files of
    killed saves are removed (those of a live process are not)."""
    model = QLearning("MazeEnv-v0", seed=0).learn(200)
    path = tmp_path / "model.zip"
    old_umask = os.umask(0o027)
    try:
        model.save(path)
    finally:
        os.umask(old_umask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o640
    path.chmod(0o604)
    model.save(path)
    assert stat.S_IMODE(path.stat().st_mode) == 0o604
    link = tmp_path / "latest.zip"
    link.symlink_to(path)
    before = QLearning.load(path).q_table
    model.learn(100)
    model.save(link)
    assert not link.is_symlink() and np.array_equal(QLearning.load(link).q_table, model.q_table)
    assert np.array_equal(QLearning.load(path).q_table, before) and not np.array_equal(before, model.q_table)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f".model.zip.{dead.pid}.k3j4h5g6.tmp"
    live = tmp_path / f".model.zip.{os.getppid()}.a1b2c3d4.tmp"
    old_style = tmp_path / ".model.zip.zz9yy8xx.tmp"
    for leftover in (stale, live, old_style):
        leftover.write_bytes(b"half a model")
    os.utime(old_style, (time.time() - 7200, time.time() - 7200))
    model.save(path)
    assert not stale.exists() and not old_style.exists() and live.exists()


@pytest.mark.slow
def test_a_save_killed_midway_leaves_the_old_file_and_no_litter(tmp_path: Path) -> None:
    """SIGKILL during save() (10 times, at random moments): the old file loads; the next save removes the leftovers."""
    path = tmp_path / "model.zip"
    ERTSQ("MazeEnv-v0", seed=0).learn(1000).save(path)
    original = path.read_bytes()
    child = textwrap.dedent(
        f"""
        import sb3_ertsq
        model = sb3_ertsq.ERTSQ("MazeEnv-v0", seed=1).learn(3000)
        print("saving", flush=True)
        while True:
            model.save({str(path)!r})
        """
    )
    jitter = random.Random(0)
    for _ in range(10):
        process = subprocess.Popen([sys.executable, "-c", child], stdout=subprocess.PIPE, text=True)
        assert process.stdout is not None and process.stdout.readline().strip() == "saving"
        time.sleep(jitter.uniform(0.0, 0.3))
        process.kill()
        process.wait()
        process.stdout.close()
        content = path.read_bytes()
        assert content == original or ERTSQ.load(path).num_timesteps == 3000
    ERTSQ("MazeEnv-v0", seed=0).learn(100).save(path)
    assert [p.name for p in tmp_path.iterdir()] == ["model.zip"]


# ---------------------------------------------------------------------------------------------------------------
# The command line
# ---------------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["-p", "bins=foo", "--n-envs", "2"], "bins must contain ints, got 'foo'"),
        (["-p", "n_envs=abc"], "n_envs must be an int, got 'abc'"),
        (["-p", "n_envs=2.5"], "n_envs must be an int, got 2.5"),
        (["-p", "env_kwargs=5"], "env_kwargs must be a mapping"),
        (["--episode-length-threshold", "nan"], "--episode-length-threshold must be a finite number"),
        (["-p", "max_leaves=1000000000"], "needs .* GB for its arrays"),
        (["--checkpoint-freq", "-1"], "--checkpoint-freq must be >= 0"),
    ],
)
def test_every_bad_flag_is_a_usage_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], message: str
) -> None:
    """Bad values exit with status 2 and a message, never a traceback."""
    with pytest.raises(SystemExit) as caught:
        cli_main(["train", "--algo", "ertsq", "--env", "MountainCarEnv-v0", "--total-timesteps", "100", "--no-progress-bar",
                  "--save-path", str(tmp_path / "m"), *argv])  # fmt: skip
    assert caught.value.code == 2
    import re

    assert re.search(message, capsys.readouterr().err)


BILLION_LAUGHS = "".join(
    ["a: &a [x, x, x, x, x, x, x, x, x, x]\n"]
    + [f"{chr(98 + k)}: &{chr(98 + k)} [{', '.join([f'*{chr(97 + k)}'] * 10)}]\n" for k in range(8)]
)


def test_names_files_and_yaml_the_system_would_refuse_are_usage_errors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Before training, each of these exits with status 2 naming the argument (no traceback, nothing trained): a
    300-character --run-name or --save-path component (ENAMETOOLONG), --tensorboard-log naming a file, a hyperparameter
    file that is not UTF-8, a YAML alias bomb given with -p or in the file (refused before anything expands it, in
    well under a second); and a huge value is cut in the message."""
    a_file = tmp_path / "a_file"
    a_file.write_text("not a folder")
    latin1 = tmp_path / "latin1.yml"
    latin1.write_bytes("MazeEnv-v0:\n  learning_rate: 0.5 # \xe9t\xe9\n".encode("latin-1"))
    bomb_file = tmp_path / "bomb.yml"
    bomb_file.write_text(BILLION_LAUGHS + "MazeEnv-v0: {bins: *i}\n")
    long = "x" * 300
    cases = [
        (["--run-name", long], r"--run-name: the name 'x+\.\.\. is 302 bytes long; names here hold at most 255"),
        (["--save-path", str(tmp_path / long / "model")], r"--save-path: the name 'x+\.\.\. is 300 bytes long"),
        (["--save-path", str(tmp_path / long)], r"--save-path: the name 'x+\.\.\. is 30\d bytes long"),
        (["--tensorboard-log", str(a_file)], "--tensorboard-log: .*a_file is a file; give a folder"),
        (["--hyperparams", str(latin1)], "latin1.yml is not UTF-8 text"),
        (["--hyperparams", str(bomb_file)], "bomb.yml: the YAML expands, its aliases followed, to more than 100000"),
        (["-p", "bins=" + BILLION_LAUGHS.replace("\n", ", ").join("{}")], "-p 'bins': the YAML expands"),
        (["-p", "learning_rate=[" + "1, " * 20_000 + "1]"], r"\.\.\. \(\d+ more characters\)"),
    ]
    for argv, message in cases:
        start = time.perf_counter()
        with pytest.raises(SystemExit) as caught:
            cli_main(["train", "--algo", "qlearning", "--env", "MazeEnv-v0", "--total-timesteps", "100", "--no-progress-bar",
                      "--save-path", str(tmp_path / "m"), *argv])  # fmt: skip
        err = capsys.readouterr().err
        assert caught.value.code == 2, (argv[0], err[-500:])
        assert re.search(message, err), (argv[0], err[-500:])
        assert "Traceback" not in err and len(err) < 5000 and time.perf_counter() - start < 5, argv[0]
    assert not (tmp_path / "m.zip").exists()


def test_the_save_path_is_checked_before_training(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A save path that is a directory is a usage error before any training."""
    (tmp_path / "model.zip").mkdir()
    (tmp_path / "folder").mkdir()
    for save_path in (tmp_path / "model", tmp_path / "folder"):
        with pytest.raises(SystemExit) as caught:
            cli_main(["train", "--algo", "qlearning", "--env", "MazeEnv-v0", "--total-timesteps", "100", "--no-progress-bar",
                      "--save-path", str(save_path)])  # fmt: skip
        assert caught.value.code == 2 and "is a directory" in capsys.readouterr().err


def test_a_failed_final_save_goes_to_a_fallback(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """When the final save fails, the model is saved in the working folder and the configuration says so."""
    target = tmp_path / "runs" / "model"
    original_save = QLearning.save

    def failing(self: Any, path: Any, *args: Any, **kwargs: Any) -> None:
        if Path(path) == target.with_suffix(".zip"):
            raise OSError(28, "No space left on device")
        original_save(self, path, *args, **kwargs)

    monkeypatch.setattr(QLearning, "save", failing)
    workdir = tmp_path / "work"
    workdir.mkdir()
    monkeypatch.chdir(workdir)
    status = cli_main(["train", "--algo", "qlearning", "--env", "MazeEnv-v0", "--total-timesteps", "2000",
                       "--no-progress-bar", "--save-path", str(target), "--run-name", "r"])  # fmt: skip
    assert status == 0
    assert (workdir / "model.zip").is_file()
    config = yaml.safe_load((workdir / "model.config.yml").read_text())
    assert config["status"] == "finished" and "No space left" in config["save_error"]
    assert config["model_path"] == str(workdir / "model.zip")


def test_a_checkpoint_that_cannot_be_written_is_a_warning(tmp_path: Path) -> None:
    """A checkpoint that cannot be written (its folder's name taken by a file) warns, naming the path and the reason,
    and learning goes on to the end."""
    from sb3_ertsq.callbacks import ModelCheckpointCallback

    (tmp_path / "taken").write_text("not a folder")
    checkpoint = ModelCheckpointCallback(tmp_path / "taken" / "model.checkpoint.zip", freq=200)
    with pytest.warns(RuntimeWarning, match=r"checkpoint at \d+ timesteps not written to .*taken.*training goes on"):
        model = QLearning("MazeEnv-v0", seed=0).learn(1000, callback=checkpoint)
    assert model.num_timesteps == 1000 and checkpoint.failures == 5 and checkpoint.saved_at is None
    assert isinstance(checkpoint.last_error, OSError)


@pytest.mark.slow
def test_a_run_whose_folder_vanishes_keeps_training_and_saves_to_the_fallback(tmp_path: Path) -> None:
    """``train --checkpoint-freq``: the run's folder replaced mid-training by a file (so every write there fails, as on
    a full disk) makes the checkpoints warnings; the run finishes (rc 0) and the final model is saved in the working
    folder, said so."""
    runs, workdir = tmp_path / "runs", tmp_path / "work"
    workdir.mkdir()
    command = [sys.executable, "-m", "sb3_ertsq.cli", "train", "--algo", "qlearning", "--env", "MazeEnv-v0",
               "--total-timesteps", "3000000", "--checkpoint-freq", "20000", "--no-progress-bar",
               "--save-path", str(runs / "model"), "--run-name", "r"]  # fmt: skip
    process = subprocess.Popen(command, cwd=workdir, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not (runs / "model.checkpoint.zip").exists() and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert process.poll() is None, "the run ended before its first checkpoint"
    while True:  # a checkpoint may recreate the folder between the two steps: then again
        shutil.rmtree(runs, ignore_errors=True)
        try:
            runs.write_text("not a folder")
            break
        except IsADirectoryError:
            continue
    _, err = process.communicate(timeout=300)
    assert process.returncode == 0, err
    assert "not written to" in err and "training goes on" in err and "Traceback" not in err
    assert f"the model is saved at {workdir / 'model.zip'}" in err
    config = yaml.safe_load((workdir / "model.config.yml").read_text())
    assert config["status"] == "finished" and config["checkpoint_failures"] >= 1
    assert QLearning.load(workdir / "model.zip").num_timesteps == 3_000_000


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_sigint_and_sigterm_save_the_run_and_exit_non_zero(tmp_path: Path, signum: int) -> None:
    """A signal during training: the model is saved, the configuration says interrupted, the exit status is 130."""
    base = tmp_path / "model"
    run_as_script = (
        f"{INTERACTIVE_SIGINT}; import runpy, sys; sys.argv = sys.argv[1:]; runpy.run_path(sys.argv[0], run_name='__main__')"
    )
    process = subprocess.Popen(
        [sys.executable, "-c", run_as_script, str(Path(__file__).resolve().parents[1] / "scripts" / "train.py"),
         "--algo", "ertsq", "--env", "MazeEnv-v0", "--total-timesteps", str(10**9), "--no-progress-bar",
         "--save-path", str(base), "--checkpoint-freq", "20000"],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    assert process.stdout is not None
    assert process.stdout.readline().startswith("run ")
    deadline = time.time() + 60
    while not (tmp_path / "model.checkpoint.zip").exists() and time.time() < deadline:
        time.sleep(0.1)
    process.send_signal(signum)
    assert process.wait(timeout=60) == 130
    process.stdout.close()
    config = yaml.safe_load((tmp_path / "model.config.yml").read_text())
    assert config["status"] == "interrupted" and config["result"]["num_timesteps"] > 0
    assert ERTSQ.load(base).num_timesteps == config["result"]["num_timesteps"]
    assert ERTSQ.load(tmp_path / "model.checkpoint.zip").num_timesteps >= 20_000


# ---------------------------------------------------------------------------------------------------------------
# What save() writes always loads
# ---------------------------------------------------------------------------------------------------------------


def test_a_model_that_would_not_load_is_not_saved(tmp_path: Path) -> None:
    """A tree whose sums were made infinite in memory, or an argument set to a value the constructor refuses: save()
    raises naming the problem and writes nothing (an older file at the path is kept)."""
    model = ERTSQ("MazeEnv-v0", seed=0).learn(500)
    path = tmp_path / "model.zip"
    model.save(path)
    kept = path.read_bytes()
    model.tree_model.leaf_stats[0, 0, 0] = np.inf
    with pytest.raises(ValueError, match=r"cannot be saved, its file would not load: the tree is inconsistent: .*NaN"):
        model.save(path)
    assert path.read_bytes() == kept
    fresh = QLearning("MazeEnv-v0", seed=0)
    fresh.gamma = 3.0
    with pytest.raises(ValueError, match=r"its arguments are not valid: gamma"):
        fresh.save(tmp_path / "other.zip")
    assert not (tmp_path / "other.zip").exists()


@pytest.mark.parametrize("planner", ["lockstep", "async"])
def test_too_large_values_are_refused_with_a_planner_process_too(tmp_path: Path, planner: str) -> None:
    """An observation of 1e200 (its Δi's square would overflow the tree's sums) is refused by the learner's half of
    the step; the planner first learns every step handed to it (119, as inline), and the model saves and loads."""
    model = ERTSQ(Poisoned(at=120, where="observation", value=1e200), seed=0, bins=4, planner=planner)
    with pytest.raises(NonFiniteValueError, match=r"beyond ±1e\+100") as caught:
        model.learn(1000)
    assert "at timestep 120" in str(caught.value)
    model.save(tmp_path / "after.zip")
    model.close()
    assert ERTSQ.load(tmp_path / "after.zip").tree_model.n_inserts == 119
