"""Chunked learning (sb3_ertsq.common.chunks, sb3_ertsq.callbacks.periods): many steps per compiled call on the native
envs, learning and reporting exactly what stepping one call at a time does.

A callback without a declared period makes ``learn()`` call it on every step (today's SB3 loop): each test learns once
so, once chunked, and compares everything a user can see.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from stable_baselines3.common.callbacks import (
    BaseCallback,
    CallbackList,
    CheckpointCallback,
    ConvertCallback,
    EvalCallback,
    EveryNTimesteps,
    StopTrainingOnMaxEpisodes,
)
from stable_baselines3.common.logger import configure
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

import sb3_ertsq
from sb3_ertsq import QLearning
from sb3_ertsq.callbacks import LearnerStatsCallback
from sb3_ertsq.callbacks.periods import NEVER, calls_until_due
from sb3_ertsq.common import chunks
from sb3_ertsq.experiment import paper_hyperparams
from sb3_ertsq.vec_env.native import MountainCarVecEnv

ENVS = ["MazeEnv-v0", "MountainCarEnv-v0"]
ALGORITHM_NAMES = ["QLearning", "ERQLearning", "DynaQ", "TreeDynaQ", "ERTSQ", "PrioritizedERTSQ"]
KEYS = {"QLearning": "qlearning", "ERQLearning": "erqlearning", "DynaQ": "dynaq", "TreeDynaQ": "treedynaq",
        "ERTSQ": "ertsq", "PrioritizedERTSQ": "prioritizedertsq"}  # fmt: skip


class EveryStep(BaseCallback):
    """A user callback without a declared period: ``learn()`` calls it on every step (today's loop)."""

    def _on_step(self) -> bool:
        return True


class Calls(BaseCallback):
    """Records the model's ``num_timesteps`` at each of its (real) calls."""

    def __init__(self) -> None:
        super().__init__()
        self.at: list[int] = []

    def _on_step(self) -> bool:
        self.at.append(self.model.num_timesteps)
        return True


class Periodic(BaseCallback):
    """A user callback that declares a period: due every ``freq`` calls; records the ``n_calls`` of its real calls."""

    def __init__(self, freq: int) -> None:
        super().__init__()
        self.freq = freq
        self.seen: list[int] = []

    def calls_until_due(self) -> int:
        return self.freq - self.n_calls % self.freq

    def _on_step(self) -> bool:
        self.seen.append(self.n_calls)
        return True


def model_of(name: str, env_id: str, env: Any = None, **extra: Any) -> Any:
    """``name`` at the paper's settings for ``env_id``, on ``env`` (default: the id's native env), seed 5."""
    settings = {**paper_hyperparams(KEYS[name], env_id), **extra}
    return getattr(sb3_ertsq, name)(env_id if env is None else env, seed=5, **settings)


def outcome(model: Any) -> dict[str, Any]:
    """What a user can see of a model after learn(): every learned array, the counters, Monitor's statistics."""
    return {
        "q": model.q_table.copy(),
        **{name: view.copy() for name, view in model.learner_state.views().items()},
        "num_timesteps": model.num_timesteps,
        "episodes": model._episode_num,
        "episode_infos": [(info["r"], info["l"]) for info in model.ep_info_buffer],
        "last_obs": {key: value.copy() for key, value in model._last_obs.items()},
        "pending": None if model._pending_actions is None else model._pending_actions[1].copy(),
    }


def assert_same(a: dict[str, Any], b: dict[str, Any]) -> None:
    assert a.keys() == b.keys()
    for key in a:
        if isinstance(a[key], np.ndarray):
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
        elif isinstance(a[key], dict):
            for name in a[key]:
                np.testing.assert_array_equal(a[key][name], b[key][name], err_msg=f"{key}[{name}]")
        else:
            assert a[key] == b[key], key


def learned(name: str, env_id: str, steps: int, chunked: bool, **extra: Any) -> dict[str, Any]:
    model = model_of(name, env_id, **extra)
    try:
        model.learn(steps, callback=None if chunked else EveryStep())
        return outcome(model)
    finally:
        model.close()


@pytest.mark.parametrize("env_id", ENVS)
@pytest.mark.parametrize("name", ALGORITHM_NAMES)
def test_chunked_learning_learns_what_step_by_step_learning_learns(name: str, env_id: str) -> None:
    """Every algorithm on both native envs: the same arrays, counters and episode statistics, bit for bit."""
    steps = 12_000 if name in ("TreeDynaQ", "ERTSQ", "PrioritizedERTSQ") else 30_000
    chunked = learned(name, env_id, steps, chunked=True)
    assert chunked["episodes"] > 0
    assert_same(chunked, learned(name, env_id, steps, chunked=False))


@pytest.mark.parametrize("name", ["QLearning", "ERTSQ"])
def test_chunked_learning_with_schedules_traces_and_several_env_copies(name: str) -> None:
    """A scheduled ε (refreshed every SCHEDULE_REFRESH_STEPS), Q(λ) traces and 3 env copies, with a budget that is not
    a multiple of the copies: still bit for bit."""
    env_id = "MountainCarEnv-v0"
    extra = {"exploration_fraction": 0.5, "exploration_final_eps": 0.01, "trace_decay": 0.6}

    def run(chunked: bool) -> dict[str, Any]:
        model = model_of(name, env_id, MountainCarVecEnv(n_envs=3, seed=2), **extra)
        try:
            model.learn(20_000, callback=None if chunked else EveryStep())
            return outcome(model)
        finally:
            model.close()

    chunked = run(True)
    assert chunked["num_timesteps"] == 20_001  # whole vectorized steps
    assert_same(chunked, run(False))


@pytest.mark.parametrize("planner", ["lockstep", "async"])
def test_chunked_learning_with_a_planner_process(planner: str) -> None:
    """The planner process's learner step runs in chunks too; lockstep is deterministic: bit for bit as step by step.
    async is not (the planner's progress is timing's), so it is checked for its counters."""
    if planner == "lockstep":
        assert_same(
            learned("ERTSQ", "MountainCarEnv-v0", 4_000, chunked=True, planner=planner),
            learned("ERTSQ", "MountainCarEnv-v0", 4_000, chunked=False, planner=planner),
        )
    else:
        result = learned("ERTSQ", "MountainCarEnv-v0", 4_000, chunked=True, planner=planner)
        assert result["num_timesteps"] == 4_000
        assert result["episodes"] == len(result["episode_infos"]) > 0


@settings(max_examples=8, deadline=None)
@given(
    first=st.integers(1, 6_000),
    second=st.integers(0, 6_000),
    env_id=st.sampled_from(ENVS),
    freq=st.integers(1, 2_000),
)
def test_learn_a_then_b_in_chunks_is_learn_a_plus_b_step_by_step(first: int, second: int, env_id: str, freq: int) -> None:
    """learn(a) then learn(b, reset_num_timesteps=False), chunked, with a callback due every ``freq`` calls, is
    learn(a + b) one step at a time; the callback's n_calls counts every step and its real calls include every due
    one."""
    split = model_of("QLearning", env_id)
    periodic = Periodic(freq)
    split.learn(first, callback=periodic)
    calls_first = periodic.n_calls
    split.learn(second, callback=periodic, reset_num_timesteps=False)
    whole = model_of("QLearning", env_id)
    whole.learn(first + second, callback=EveryStep())
    assert_same(outcome(split), outcome(whole))
    assert calls_first == first and periodic.n_calls == first + second
    due = set(range(freq, first + 1, freq)) | set(range(freq, first + second + 1, freq))
    assert due <= set(periodic.seen)


def test_sb3_callbacks_with_known_periods_run_at_their_steps(tmp_path: Path) -> None:
    """CheckpointCallback, EvalCallback, EveryNTimesteps and StopTrainingOnMaxEpisodes: chunked, they act at exactly the
    steps they act at step by step (the checkpoints' names, the evaluations' timesteps, the stop)."""

    def run(chunked: bool, folder: Path) -> tuple[dict[str, Any], list[str], list[int], list[int]]:
        model = model_of("QLearning", "MountainCarEnv-v0")
        every = Calls()
        evaluated = Calls()
        evaluate = EvalCallback(
            MountainCarVecEnv(seed=9), eval_freq=3_000, n_eval_episodes=1, callback_after_eval=evaluated, warn=False
        )
        callbacks = [
            CheckpointCallback(save_freq=2_500, save_path=str(folder)),
            evaluate,
            EveryNTimesteps(n_steps=1_700, callback=every),
            StopTrainingOnMaxEpisodes(max_episodes=40),
        ]
        model.learn(200_000, callback=CallbackList(callbacks if chunked else [*callbacks, EveryStep()]))
        files = sorted(path.name for path in folder.iterdir())
        return outcome(model), files, evaluated.at, every.at

    chunked, step_by_step = run(True, tmp_path / "chunked"), run(False, tmp_path / "steps")
    assert_same(chunked[0], step_by_step[0])
    assert chunked[0]["episodes"] == 40  # StopTrainingOnMaxEpisodes stopped both at the 40th episode's end
    assert chunked[1:] == step_by_step[1:]
    assert len(chunked[1]) >= 2 and len(chunked[2]) >= 2 and len(chunked[3]) >= 2


def scalars(logdir: Path) -> dict[str, list[tuple[int, float]]]:
    runs = [path for path in logdir.iterdir() if path.is_dir()]
    assert len(runs) == 1, runs
    events = EventAccumulator(str(runs[0]), size_guidance={"scalars": 0})
    events.Reload()
    return {tag: [(p.step, p.value) for p in events.Scalars(tag)] for tag in events.Tags()["scalars"]}


@pytest.mark.parametrize("name", ["QLearning", "ERTSQ"])
def test_the_tensorboard_curves_are_those_of_step_by_step_learning(name: str, tmp_path: Path) -> None:
    """With TensorBoard and the default logging callbacks (the learner statistics every 1000 calls, the partition
    image of ERTS-Q): every scalar curve, steps and values, as step by step (the clock's fps aside)."""
    curves = []
    for chunked in (True, False):
        folder = tmp_path / str(chunked)
        model = model_of(name, "MountainCarEnv-v0", tensorboard_log=str(folder))
        model.learn(15_000, callback=None if chunked else EveryStep(), log_interval=2)
        model.close()
        curves.append({tag: points for tag, points in scalars(folder).items() if tag != "time/fps"})
    assert "rollout/ep_len_mean" in curves[0] and "train/td_error" in curves[0]
    assert curves[0] == curves[1]


def test_the_logger_records_the_values_of_step_by_step_learning(tmp_path: Path) -> None:
    """The values dumped to a CSV logger, row by row (the clock's columns aside)."""
    rows = []
    for chunked in (True, False):
        model = model_of("DynaQ", "MazeEnv-v0")
        model.set_logger(configure(str(tmp_path / str(chunked)), ["csv"]))
        stats = LearnerStatsCallback(log_freq=777)
        model.learn(40_000, callback=stats if chunked else [stats, EveryStep()], log_interval=3)
        model.logger.close()
        text = (tmp_path / str(chunked) / "progress.csv").read_text().splitlines()
        header = text[0].split(",")
        keep = [k for k, column in enumerate(header) if column not in ("time/fps", "time/time_elapsed")]
        rows.append([[line.split(",")[k] for k in keep] for line in text])
    assert len(rows[0]) > 3
    assert rows[0] == rows[1]


def test_a_callback_without_a_period_is_called_on_every_step() -> None:
    """SB3's protocol where nothing is declared: a plain BaseCallback, or a function, sees every step."""
    model = model_of("QLearning", "MazeEnv-v0")
    calls = Calls()
    seen = []
    model.learn(3_000, callback=CallbackList([calls, ConvertCallback(lambda _locals, _globals: seen.append(1) is None)]))
    assert calls.at == list(range(1, 3_001))
    assert len(seen) == 3_000


def test_chunks_return_at_the_calls_that_are_due() -> None:
    """A declared period is honoured: every due call and every episode end is a real call, and few others are."""
    model = model_of("QLearning", "MountainCarEnv-v0")
    periodic = Periodic(1_000)
    model.learn(10_000, callback=periodic)
    ends = EpisodeEnds()
    model_of("QLearning", "MountainCarEnv-v0").learn(10_000, callback=ends)
    assert ends.calls and set(range(1_000, 10_001, 1_000)) | set(ends.calls) <= set(periodic.seen)
    assert periodic.n_calls == 10_000
    assert len(periodic.seen) < 200  # (chunks of >= 256 steps between them)


class EpisodeEnds(BaseCallback):
    """The ``n_calls`` of the calls on which an episode ended (called on every step)."""

    def __init__(self) -> None:
        super().__init__()
        self.calls: list[int] = []

    def _on_step(self) -> bool:
        if self.locals["dones"].any():
            self.calls.append(self.n_calls)
        return True


def test_the_chunk_size_follows_the_clock() -> None:
    """Chunks grow while they run well under CHUNK_SECONDS and shrink above it; cut-short chunks say nothing."""
    size = chunks.FIRST_CHUNK_STEPS
    assert chunks.chunk_size(size, size, size, chunks.CHUNK_SECONDS / 10) == 2 * size
    assert chunks.chunk_size(size, size, size, chunks.CHUNK_SECONDS * 3) == size // 2
    assert chunks.chunk_size(size, 10, size, chunks.CHUNK_SECONDS * 3) == size
    assert (
        chunks.chunk_size(chunks.MAX_CHUNK_STEPS, chunks.MAX_CHUNK_STEPS, chunks.MAX_CHUNK_STEPS, 0.0)
        == chunks.MAX_CHUNK_STEPS
    )
    assert chunks.chunk_size(1, 1, 1, 10.0) == 1


def test_a_bad_declared_period_is_refused() -> None:
    """calls_until_due() must give an int >= 1 or None; anything else is named."""

    class Bad(BaseCallback):
        def calls_until_due(self) -> Any:
            return 0

        def _on_step(self) -> bool:
            return True

    with pytest.raises(ValueError, match=r"Bad.calls_until_due\(\) must be an int >= 1 or None, got 0"):
        QLearning("MazeEnv-v0", seed=0).learn(100, callback=Bad())


def test_periods_of_the_sb3_callbacks(tmp_path: Path) -> None:
    """The rules for SB3's classes, and a subclass that changes _on_step is not trusted."""
    model = QLearning("MazeEnv-v0", seed=0)
    checkpoint = CheckpointCallback(save_freq=10, save_path=str(tmp_path))
    checkpoint.init_callback(model)
    checkpoint.n_calls = 23
    assert calls_until_due(checkpoint) == 7
    assert calls_until_due(StopTrainingOnMaxEpisodes(3)) == NEVER

    class Custom(CheckpointCallback):
        def _on_step(self) -> bool:
            return True

    assert calls_until_due(Custom(save_freq=10, save_path=str(tmp_path))) is None
    every = EveryNTimesteps(n_steps=100, callback=Calls())
    every.init_callback(model)
    model.num_timesteps, every.last_time_trigger = 250, 200
    assert calls_until_due(every) == 50
    assert calls_until_due(CallbackList([checkpoint, every])) == 7
    assert calls_until_due(CallbackList([checkpoint, EveryStep()])) is None


class Quiet(Periodic):
    """A declared period that needs no episode end: chunks run on through them."""

    def needs_episode_ends(self) -> bool:
        return False


@pytest.mark.parametrize("log_interval", [None, 1, 7])
def test_episodes_that_end_inside_a_chunk_reach_monitors_statistics(log_interval: int | None) -> None:
    """Where no callback needs episode ends, a chunk runs through them: the episode count, ep_info_buffer and the
    learned arrays (the mean TD error restarted at each log dump among them) are still step by step's, and the
    callback's real calls are far fewer than the episodes."""
    quiet = Quiet(5_000)
    chunked = model_of("QLearning", "MazeEnv-v0")
    chunked.learn(400_000, callback=quiet, log_interval=log_interval)
    stepped = model_of("QLearning", "MazeEnv-v0")
    stepped.learn(400_000, callback=EveryStep(), log_interval=log_interval)
    assert_same(outcome(chunked), outcome(stepped))
    assert quiet.n_calls == 400_000 and set(range(5_000, 400_001, 5_000)) <= set(quiet.seen)
    if log_interval != 1:
        assert chunked._episode_num > 100 and len(quiet.seen) < chunked._episode_num / 2
