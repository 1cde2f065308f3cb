"""TensorBoard logging through SB3 callbacks: the tags learn() writes, read back from the event files."""

from __future__ import annotations

import io
import math
from collections import deque
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from PIL import Image as PILImage
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

import sb3_ertsq
from sb3_ertsq import DynaQ, ERQLearning, QLearning
from sb3_ertsq.callbacks import (
    EpisodesToThresholdCallback,
    HParamCallback,
    LearnerStatsCallback,
    LoggingCallbackList,
    PeriodicCallback,
    PeriodicProgressBarCallback,
    TreePartitionImageCallback,
)
from sb3_ertsq.callbacks.defaults import DefaultLoggingCallbacks, default_logging_callbacks
from sb3_ertsq.callbacks.partition import render_partition

# The paper's mountain-car settings (Table I) and grid: episodes end within the 2000-step limit.
MOUNTAIN_CAR = {"learning_rate": 0.7, "gamma": 0.8, "exploration_rate": 0.05, "bins": [40, 40]}
TREE_ALGORITHMS = ["TreeDynaQ", "ERTSQ"]


def read_run(logdir: Path) -> EventAccumulator:
    """The events of the one TensorBoard run under ``logdir``, every scalar and image kept."""
    runs = [path for path in logdir.iterdir() if path.is_dir()]
    assert len(runs) == 1, runs
    events = EventAccumulator(str(runs[0]), size_guidance={"scalars": 0, "images": 0, "tensors": 0})
    events.Reload()
    return events


def check_scalars(events: EventAccumulator, tags: list[str]) -> dict[str, list[Any]]:
    """Each tag exists, its steps strictly increase and its values are finite; returns the events per tag."""
    found = events.Tags()["scalars"]
    missing = [tag for tag in tags if tag not in found]
    assert not missing, f"missing {missing}; found {found}"
    series = {}
    for tag in tags:
        points = events.Scalars(tag)
        steps = [p.step for p in points]
        assert steps == sorted(set(steps)), f"{tag}: steps not increasing {steps}"
        assert all(math.isfinite(p.value) for p in points), tag
        series[tag] = points
    return series


def all_callbacks(callback: BaseCallback) -> list[BaseCallback]:
    """``callback`` and every callback nested in it."""
    found = [callback]
    for child in getattr(callback, "callbacks", []):
        found.extend(all_callbacks(child))
    return found


def test_sb3_standard_tags(tmp_path):
    """A plain QLearning(..., tensorboard_log=dir).learn(n) writes SB3's rollout/time keys and train/td_error."""
    model = QLearning("MountainCarEnv-v0", tensorboard_log=str(tmp_path), seed=0, **MOUNTAIN_CAR)
    model.learn(20_000, log_interval=1)
    series = check_scalars(read_run(tmp_path), ["rollout/ep_len_mean", "rollout/ep_rew_mean", "time/fps", "train/td_error"])
    assert len(series["rollout/ep_len_mean"]) == model._episode_num
    assert all(p.value > 0 for p in series["train/td_error"])


def test_planning_and_replay_tags(tmp_path):
    """ERQLearning logs replay/size and planning/*: updates = N x calls recorded (cumulative), size = min(calls, capacity)."""
    model = ERQLearning(
        "MountainCarEnv-v0", tensorboard_log=str(tmp_path), seed=0, buffer_size=7_000, planning_steps=3, **MOUNTAIN_CAR
    )
    model.learn(20_000, log_interval=1)
    series = check_scalars(read_run(tmp_path), ["planning/updates", "planning/td_error", "replay/size"])
    for point in series["planning/updates"]:
        # recorded at every 1000th call, written at the next dump (which comes before the callback on its step)
        assert point.value == 3 * 1000 * ((point.step - 1) // 1000)
    for point in series["replay/size"]:
        assert point.value == min(1000 * ((point.step - 1) // 1000), 7_000)
    assert all(p.value > 0 for p in series["planning/td_error"])


def test_dyna_model_tags(tmp_path):
    """DynaQ logs planning/updates, planning/td_error and the model's observed (cell, action) pairs."""
    model = DynaQ("MountainCarEnv-v0", tensorboard_log=str(tmp_path), seed=0, **MOUNTAIN_CAR)
    model.learn(10_000, log_interval=1)
    series = check_scalars(read_run(tmp_path), ["planning/updates", "planning/td_error", "planning/observed_pairs"])
    pairs = [p.value for p in series["planning/observed_pairs"]]
    assert pairs == sorted(pairs) and pairs[-1] <= model.dyna_model.n_observed_pairs


@pytest.mark.parametrize("name", TREE_ALGORITHMS)
def test_tree_tags_and_partition_image(name, tmp_path):
    """The tree methods log tree/n_leaves, tree/depth and partition images that decode to (400, 400, 3)."""
    model = getattr(sb3_ertsq, name)("MountainCarEnv-v0", tensorboard_log=str(tmp_path), seed=0)
    model.learn(30_000, log_interval=1)
    events = read_run(tmp_path)
    series = check_scalars(events, ["tree/n_leaves", "tree/depth", "planning/updates", "planning/td_error"])
    assert all(p.value >= 1 and p.value == int(p.value) for p in series["tree/n_leaves"])
    images = events.Images("tree/partition")
    assert images and [i.step for i in images] == sorted({i.step for i in images})
    assert images[-1].step <= model.num_timesteps
    for image in images:
        decoded = np.asarray(PILImage.open(io.BytesIO(image.encoded_image_string)).convert("RGB"))
        assert decoded.shape == (400, 400, 3) and decoded.std() > 0


class FakeTree:
    """A duck-typed tree model: a fixed 3-leaf partition of the mountain-car box."""

    n_leaves = 3
    depth = 2
    n_samples = 17

    def partition_2d(self, dims: tuple[int, int] = (0, 1)) -> list[tuple[np.ndarray, np.ndarray]]:
        return [
            (np.array([-1.2, -0.07]), np.array([0.0, 0.07])),
            (np.array([0.0, -0.07]), np.array([0.6, 0.0])),
            (np.array([0.0, 0.0]), np.array([np.inf, np.inf])),
        ]


def test_duck_typed_tree_model(tmp_path):
    """Any model with a tree_model (n_leaves, depth, partition_2d) and a 2-D grid gets the tree tags and the image."""
    model = QLearning("MountainCarEnv-v0", tensorboard_log=str(tmp_path), seed=0, **MOUNTAIN_CAR)
    model.tree_model = FakeTree()  # type: ignore[attr-defined]
    model.learn(5_000, log_interval=1, callback=TreePartitionImageCallback(freq=500))
    events = read_run(tmp_path)
    series = check_scalars(events, ["tree/n_leaves", "tree/depth", "tree/n_samples"])
    assert {p.value for p in series["tree/n_leaves"]} == {3.0}
    images = events.Images("tree/partition")
    # the tree never changes: one image
    assert len(images) == 1
    assert PILImage.open(io.BytesIO(images[0].encoded_image_string)).size == (400, 400)


class GrowingTree(FakeTree):
    """A duck-typed tree model that gains a leaf every 700 timesteps of its model."""

    def __init__(self, model: Any) -> None:
        self.model = model

    @property
    def n_leaves(self) -> int:  # type: ignore[override]
        return 3 + self.model.num_timesteps // 700


def test_final_partition_written_at_training_end(tmp_path):
    """A tree that changed since the last image gets a final image at the last timestep, past the last dump."""
    model = QLearning("MountainCarEnv-v0", tensorboard_log=str(tmp_path), seed=0, **MOUNTAIN_CAR)
    model.tree_model = GrowingTree(model)  # type: ignore[attr-defined]
    callback = TreePartitionImageCallback(freq=1000, max_time_fraction=None)
    model.learn(4_500, log_interval=1, callback=callback)
    steps = [image.step for image in read_run(tmp_path).Images("tree/partition")]
    assert steps[-1] == 4_500 and callback.n_images == 5


def test_render_partition_formats():
    """render_partition gives the same HWC uint8 image for (n, 4) boxes and (low, high) pairs; bad boxes raise."""
    boxes = np.array([[0.0, 0.0, 0.5, 1.0], [0.5, 0.0, 1.0, 0.5], [0.5, 0.5, 1.0, 1.0]])
    pairs = [(b[:2], b[2:]) for b in boxes]
    image = render_partition(boxes, [0, 0], [1, 1], size=(300, 200))
    assert image.shape == (200, 300, 3) and image.dtype == np.uint8 and image.std() > 0
    assert np.array_equal(image, render_partition(pairs, [0, 0], [1, 1], size=(300, 200)))
    # infinite edges are clipped to the bounds
    clipped = render_partition([(np.array([0.0, 0.0]), np.array([np.inf, 1.0]))], [0, 0], [1, 1])
    assert np.array_equal(clipped, render_partition(np.array([[0.0, 0.0, 1.0, 1.0]]), [0, 0], [1, 1]))
    with pytest.raises(ValueError, match="box 0"):
        render_partition([(1.0, 2.0, 3.0)], [0, 0], [1, 1])
    with pytest.raises(ValueError, match="finite"):
        render_partition(boxes, [0, 0], [np.inf, 1])


def test_hparams_logged(tmp_path):
    """The HPARAMS tab gets the constructor hyperparameters and the rollout metrics."""
    from tensorboard.plugins.hparams import plugin_data_pb2

    model = DynaQ("MountainCarEnv-v0", tensorboard_log=str(tmp_path), seed=0, planning_steps=4, **MOUNTAIN_CAR)
    model.learn(5_000, log_interval=1)
    content = read_run(tmp_path).PluginTagToContent("hparams")
    start = plugin_data_pb2.HParamsPluginData.FromString(content["_hparams_/session_start_info"]).session_start_info
    assert start.hparams["planning_steps"].number_value == 4
    assert start.hparams["learning_rate"].number_value == pytest.approx(0.7)
    assert start.hparams["algo"].string_value == "DynaQ"
    assert start.hparams["bins"].string_value == "[40, 40]"
    experiment = plugin_data_pb2.HParamsPluginData.FromString(content["_hparams_/experiment"]).experiment
    assert {m.name.tag for m in experiment.metric_infos} == {"rollout/ep_len_mean", "rollout/ep_rew_mean"}


def test_defaults_only_when_the_logger_writes():
    """No logger output: learn() keeps the user's callback as it is; with TensorBoard it adds the defaults once."""
    quiet = DynaQ("MountainCarEnv-v0", seed=0)
    _, callback = quiet._setup_learn(100, None)
    assert isinstance(callback, ConvertCallback)
    assert default_logging_callbacks(quiet) == []


def test_user_callback_replaces_the_default(tmp_path):
    """A LearnerStatsCallback of the user's replaces the default one; the others come in one DefaultLoggingCallbacks."""
    model = DynaQ("MountainCarEnv-v0", tensorboard_log=str(tmp_path), seed=0)
    mine = LearnerStatsCallback(log_freq=10)
    _, callback = model._setup_learn(100, CallbackList([mine]))
    kinds = [type(cb) for cb in all_callbacks(callback)]
    assert kinds.count(LearnerStatsCallback) == 1 and mine in all_callbacks(callback)
    assert kinds.count(HParamCallback) == 1 and kinds.count(DefaultLoggingCallbacks) == 1


def test_logging_leaves_learning_unchanged(tmp_path):
    """The same seed gives the same Q-table and episodes with and without TensorBoard logging."""
    plain = ERQLearning("MountainCarEnv-v0", seed=3, **MOUNTAIN_CAR).learn(8_000)
    logged = ERQLearning("MountainCarEnv-v0", seed=3, tensorboard_log=str(tmp_path), **MOUNTAIN_CAR)
    logged.learn(8_000, log_interval=1)
    assert np.array_equal(plain.q_table, logged.q_table)
    assert plain._episode_num == logged._episode_num


class Recorder(PeriodicCallback):
    """Remembers the n_calls at which it acted."""

    def __init__(self, freq: int) -> None:
        super().__init__(freq)
        self.acted: list[int] = []

    def _on_step(self) -> bool:
        self.acted.append(self.n_calls)
        return True


def test_logging_callback_list_steps_like_a_callback_list():
    """Periodic children of a LoggingCallbackList act at the same calls as when stepped on every call."""
    stub: Any = SimpleNamespace(num_timesteps=0, get_env=lambda: None, logger=None)
    grouped, alone = [Recorder(3), Recorder(5)], [Recorder(3), Recorder(5)]
    group = LoggingCallbackList([*grouped, HParamCallback()])
    group.init_callback(stub)
    for callback in alone:
        callback.init_callback(stub)
    for _ in range(31):
        stub.num_timesteps += 1
        group.on_step()
        for callback in alone:
            callback.on_step()
    assert [cb.acted for cb in grouped] == [cb.acted for cb in alone] == [list(range(3, 31, 3)), list(range(5, 31, 5))]


def threshold_stub(lengths_so_far: list[int]) -> Any:
    """A model stub whose Monitor buffer holds the given episode lengths."""
    return SimpleNamespace(
        num_timesteps=0,
        _episode_num=len(lengths_so_far),
        get_env=lambda: None,
        ep_info_buffer=deque(({"l": n, "r": 0.0} for n in lengths_so_far), maxlen=100),
        logger=SimpleNamespace(record=lambda *args, **kwargs: None),
    )


@pytest.mark.parametrize("window", [1, 3, 5])
def test_episodes_to_threshold_matches_brute_force(window):
    """EpisodesToThresholdCallback finds the first episode whose trailing window mean is <= the threshold."""
    rng = np.random.default_rng(window)
    lengths = [int(n) for n in rng.integers(100, 2000, size=300) - np.arange(300) * 5]
    threshold = 700.0
    expected = next(
        (i + 1 for i in range(window - 1, len(lengths)) if np.mean(lengths[i + 1 - window : i + 1]) <= threshold), None
    )
    stub = threshold_stub([])
    callback = EpisodesToThresholdCallback(threshold, window=window)
    callback.init_callback(stub)
    done = 0
    while done < len(lengths):
        # one to three episodes end on a step
        new = min(int(rng.integers(1, 4)), len(lengths) - done)
        stub.ep_info_buffer.extend({"l": n, "r": 0.0} for n in lengths[done : done + new])
        done += new
        stub._episode_num = done
        callback.on_step()
        callback.on_step()  # a step without episode ends
    assert expected is not None and callback.episodes_to_threshold == expected


def test_episodes_to_threshold_stops_training(tmp_path):
    """stop_on_threshold ends learn() at the episode that reaches the threshold, and the metric is logged."""
    model = QLearning("MountainCarEnv-v0", tensorboard_log=str(tmp_path), seed=0, **MOUNTAIN_CAR)
    callback = EpisodesToThresholdCallback(threshold=1e9, window=2, stop_on_threshold=True)
    model.learn(100_000, callback=callback, log_interval=1)
    assert callback.episodes_to_threshold == 2 and model._episode_num == 2 and model.num_timesteps < 100_000
    with pytest.raises(ValueError, match="threshold"):
        EpisodesToThresholdCallback(threshold=float("nan"))


def test_periodic_progress_bar_reaches_the_total():
    """The progress bar that updates every 1000 calls still ends at the total, and learn(progress_bar=True) uses it."""
    model = QLearning("MountainCarEnv-v0", seed=0)
    bar = PeriodicProgressBarCallback(freq=1000)
    model.learn(2_345, callback=bar)
    assert bar.pbar.n == 2_345
    _, callback = model._setup_learn(10, None, progress_bar=True)
    assert any(isinstance(cb, PeriodicProgressBarCallback) for cb in all_callbacks(callback))
