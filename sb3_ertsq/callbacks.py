"""SB3 callbacks that log the learners' own metrics: planning, replay, the tree model, its partition, the hyperparameters.

Every class here is a plain :class:`~stable_baselines3.common.callbacks.BaseCallback`: pass it to ``learn(callback=...)``
alone, in a list or in a :class:`~stable_baselines3.common.callbacks.CallbackList`, next to SB3's own callbacks.
Values go through the model's SB3 logger (``self.logger.record``) and are written at its next dump, so they land in
every output the logger has (TensorBoard, stdout, csv, ...); images and hyperparameters go to TensorBoard only.

Whenever the model's logger writes somewhere, ``learn()`` of every sb3_ertsq algorithm attaches the callbacks of
:func:`sb3_ertsq.common.default_callbacks.default_logging_callbacks` by itself, so a plain
``ERTSQ("MazeEnv-v0", tensorboard_log="runs").learn(200_000)`` shows the tree, planning and replay curves too.

The learning loop runs at hundreds of thousands of env steps a second and calls the callback on every step, so the
periodic callbacks here override ``on_step`` itself: on most calls it is one increment and one test (about 60 ns).
The default callbacks are stepped through one :class:`LoggingCallbackList`, which shares a single such counter.
"""

from __future__ import annotations

import inspect
import math
import time
import warnings
from collections.abc import Sequence
from itertools import islice
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ProgressBarCallback
from stable_baselines3.common.logger import HParam, Image, TensorBoardOutputFormat

from sb3_ertsq.common.validation import check_int, check_real
from sb3_ertsq.plotting import PartitionRenderer

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm

# Values SB3 should send to TensorBoard only (an image or an HParam has no text form).
TENSORBOARD_ONLY = ("stdout", "log", "json", "csv")
# Constructor arguments that are plumbing, not hyperparameters.
_NOT_HYPERPARAMETERS = frozenset(
    {"self", "policy", "env", "tensorboard_log", "policy_kwargs", "verbose", "device", "_init_setup_model"}
)
# Where a constructor argument is stored under another name on the model.
_STORED_AS = {"stats_window_size": "_stats_window_size"}


class PeriodicCallback(BaseCallback):
    """Base of callbacks that act once every ``freq`` calls (one call per ``env.step()``, i.e. ``n_envs`` timesteps).

    ``on_step`` is overridden so that the calls in between cost one increment and one test: ``num_timesteps`` is
    refreshed, and ``_on_step`` runs, only on the calls that are due. Subclasses implement ``_on_step``.

    :param freq: act every ``freq`` calls (>= 1)
    :param verbose: 0 silent, 1 info messages
    """

    def __init__(self, freq: int, verbose: int = 0) -> None:
        super().__init__(verbose=verbose)
        self.freq = check_int("freq", freq, 1)

    def on_step(self) -> bool:
        self.n_calls += 1
        if self.n_calls % self.freq:
            return True
        self.num_timesteps = self.model.num_timesteps
        return self._on_step()


class LearnerStatsCallback(PeriodicCallback):
    """Records the learner's planning, replay and tree-model statistics every ``log_freq`` calls.

    Which keys appear depends on what the model has (duck-typed, so any algorithm with the same attributes works):

    - ``planning/updates``: planning (or replay) updates since this callback started (cumulative, as SB3's
      ``train/n_updates``); ``planning/td_error``: their mean |TD error| since the previous written value
      (models with ``planning_steps`` and ``planning_statistics()``: ERQLearning, DynaQ, TreeDynaQ, ERTSQ);
    - ``planning/observed_pairs``: the (cell, action) pairs a Dyna model has seen (``model.dyna_model``);
    - ``replay/size``: the experiences stored in the replay table (``model.experience_table``);
    - ``tree/n_leaves``, ``tree/depth``, ``tree/n_samples``: the tree model's size (``model.tree_model``).

    The values are written at the logger's next dump (every ``log_interval`` episodes in ``learn()``).

    :param log_freq: record every ``log_freq`` calls (>= 1)
    :param verbose: 0 silent, 1 info messages
    """

    def __init__(self, log_freq: int = 1000, verbose: int = 0) -> None:
        super().__init__(freq=log_freq, verbose=verbose)
        self.log_freq = self.freq
        self.planning_updates = 0
        self._pending_updates = 0
        self._pending_td_sum = 0.0

    def _init_callback(self) -> None:
        self.planning_updates = 0
        self._pending_updates = 0
        self._pending_td_sum = 0.0

    def _on_step(self) -> bool:
        self.record_stats()
        return True

    def record_stats(self) -> None:
        """Record the current statistics on the model's logger now."""
        model: Any = self.model
        if getattr(model, "planning_steps", None) is not None and hasattr(model, "planning_statistics"):
            updates, mean_td = model.planning_statistics(reset=True)
            # A dump empties the logger: a key still there has not been written, so its window goes on.
            if "planning/td_error" not in getattr(self.logger, "name_to_value", {}):
                self._pending_updates, self._pending_td_sum = 0, 0.0
            if updates:
                self._pending_updates += updates
                self._pending_td_sum += mean_td * updates
            self.planning_updates += updates
            self.logger.record("planning/updates", self.planning_updates)
            if self._pending_updates:
                self.logger.record("planning/td_error", self._pending_td_sum / self._pending_updates)
        dyna_model = getattr(model, "dyna_model", None)
        if dyna_model is not None:
            self.logger.record("planning/observed_pairs", int(dyna_model.n_observed_pairs))
        table = getattr(model, "experience_table", None)
        if table is not None:
            self.logger.record("replay/size", int(table.size))
        tree = getattr(model, "tree_model", None)
        if tree is not None:
            self.logger.record("tree/n_leaves", int(tree.n_leaves))
            self.logger.record("tree/depth", int(tree.depth))
            if hasattr(tree, "n_samples"):
                self.logger.record("tree/n_samples", int(tree.n_samples))


class TreePartitionImageCallback(PeriodicCallback):
    """Records an image of the tree model's partition of a 2-D state space (TensorBoard only).

    Every ``freq`` calls, if the tree has changed since the last image, the partition is drawn and recorded as SB3's
    ``Image(array, "HWC")`` under ``key`` (written at the logger's next dump); at the end of training the final
    partition (or the image still waiting for a dump) is written straight to the TensorBoard outputs. The model must
    have ``tree_model.partition_2d()``, ``tree_model.n_leaves`` and ``grid`` (the state bounds ``low``/``high``). An
    image takes a few milliseconds; images are skipped while drawing has taken more than ``max_time_fraction`` of the
    training time.

    :param freq: consider an image every ``freq`` calls (>= 1)
    :param key: the logger key (TensorBoard image tag)
    :param size: the image's (width, height) in pixels
    :param dims: the two state dimensions drawn
    :param max_time_fraction: the largest share of the wall-clock time spent drawing (None: no limit)
    :param verbose: 0 silent, 1 info messages
    """

    def __init__(
        self,
        freq: int = 10_000,
        key: str = "tree/partition",
        size: tuple[int, int] = (400, 400),
        dims: tuple[int, int] = (0, 1),
        max_time_fraction: float | None = 0.02,
        verbose: int = 0,
    ) -> None:
        super().__init__(freq=freq, verbose=verbose)
        if max_time_fraction is not None and not 0.0 < max_time_fraction <= 1.0:
            raise ValueError(f"max_time_fraction must lie in (0, 1] or be None, got {max_time_fraction!r}")
        self.key = key
        self.size = size
        self.dims = dims
        self.max_time_fraction = max_time_fraction
        self.n_images = 0
        self._renderer: PartitionRenderer | None = None
        self._drawn: tuple[int, int] | None = None
        self._drawing_time = 0.0
        self._start = 0.0

    def _init_callback(self) -> None:
        if not hasattr(self.model, "tree_model"):
            raise TypeError(f"TreePartitionImageCallback needs a model with a tree_model, got {type(self.model).__name__}")

    def _on_training_start(self) -> None:
        if self._renderer is None:
            # matplotlib's import and the axes' first drawing (~0.5 s) stay out of the drawing-time budget
            self._renderer = self._make_renderer()
        self._drawn = None
        self._drawing_time = 0.0
        self._start = time.perf_counter()

    def _make_renderer(self) -> PartitionRenderer:
        grid: Any = self.model.grid  # type: ignore[attr-defined]
        dims = list(self.dims)
        return PartitionRenderer(
            np.asarray(grid.low, dtype=np.float64)[dims],
            np.asarray(grid.high, dtype=np.float64)[dims],
            size=self.size,
            labels=(f"state[{self.dims[0]}]", f"state[{self.dims[1]}]"),
        )

    def render(self) -> np.ndarray:
        """The partition image of the model's tree now, shape (height, width, 3) uint8."""
        model: Any = self.model
        tree = model.tree_model
        if self._renderer is None:
            self._renderer = self._make_renderer()
        try:
            boxes = tree.partition_2d(dims=self.dims)
        except TypeError:
            boxes = tree.partition_2d()
        title = f"{type(model).__name__}: {int(tree.n_leaves)} leaves, depth {int(tree.depth)}, t={model.num_timesteps}"
        return self._renderer(boxes, title)

    def _changed(self) -> bool:
        tree = self.model.tree_model  # type: ignore[attr-defined]
        return self._drawn != (int(tree.n_leaves), int(tree.depth))

    def _draw(self) -> np.ndarray:
        began = time.perf_counter()
        image = self.render()
        tree = self.model.tree_model  # type: ignore[attr-defined]
        self._drawn = (int(tree.n_leaves), int(tree.depth))
        self._drawing_time += time.perf_counter() - began
        self.n_images += 1
        return image

    def _on_step(self) -> bool:
        if not self._changed():
            return True
        if self.max_time_fraction is not None and self._drawn is not None:
            if self._drawing_time > self.max_time_fraction * (time.perf_counter() - self._start):
                return True
        self.logger.record(self.key, Image(self._draw(), "HWC"), exclude=TENSORBOARD_ONLY)
        return True

    def _on_training_end(self) -> None:
        # The last dump is behind us: the final partition goes straight to the TensorBoard outputs.
        outputs = [fmt for fmt in getattr(self.logger, "output_formats", ()) if isinstance(fmt, TensorBoardOutputFormat)]
        pending = getattr(self.logger, "name_to_value", {}).pop(self.key, None)
        getattr(self.logger, "name_to_excluded", {}).pop(self.key, None)
        image = Image(self._draw(), "HWC") if outputs and self._changed() else pending
        if outputs and isinstance(image, Image):
            for fmt in outputs:
                fmt.write({self.key: image}, {self.key: TENSORBOARD_ONLY}, step=self.model.num_timesteps)


def _hparam_value(value: Any) -> bool | str | float | int:
    """A value TensorBoard's HPARAMS tab accepts (numbers, strings, booleans); others as their text."""
    if isinstance(value, (bool, str, int, float)):
        return value
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return str(value.tolist())
    return str(value)


def algorithm_hyperparameters(model: BaseAlgorithm) -> dict[str, Any]:
    """The model's constructor hyperparameters (not env, logging or device), as the model holds them now.

    :param model: an algorithm
    :return: ``{name: value}``; ``bins`` is the grid actually used when the model has one
    """
    values: dict[str, Any] = {}
    for name in inspect.signature(type(model).__init__).parameters:
        if name in _NOT_HYPERPARAMETERS:
            continue
        attribute = _STORED_AS.get(name, name)
        if hasattr(model, attribute):
            values[name] = getattr(model, attribute)
    grid = getattr(model, "grid", None)
    if grid is not None and hasattr(grid, "bins"):
        values["bins"] = [int(b) for b in np.asarray(grid.bins).ravel()]
    return values


class HParamCallback(BaseCallback):
    """Records the hyperparameters (SB3's ``HParam``) at the start of training, for TensorBoard's HPARAMS tab.

    :param hparams: extra entries (e.g. the env id, ``n_envs``, ``total_timesteps``), merged over
        :func:`algorithm_hyperparameters` of the model
    :param metrics: the scalar tags the HPARAMS tab shows next to each run
    :param verbose: 0 silent, 1 info messages
    """

    def __init__(
        self,
        hparams: dict[str, Any] | None = None,
        metrics: Sequence[str] = ("rollout/ep_len_mean", "rollout/ep_rew_mean"),
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose=verbose)
        if not metrics:
            raise ValueError("HParamCallback needs at least one metric tag")
        self.hparams = dict(hparams or {})
        self.metrics = tuple(metrics)

    def hparam_dict(self) -> dict[str, bool | str | float | int]:
        """The hyperparameters logged: the model's, then ``hparams`` over them."""
        values = {"algo": type(self.model).__name__, **algorithm_hyperparameters(self.model), **self.hparams}
        return {name: _hparam_value(value) for name, value in values.items()}

    def _on_training_start(self) -> None:
        # The metric values are placeholders: TensorBoard reads the scalar tags of the same names.
        metric_dict = dict.fromkeys(self.metrics, 0.0)
        self.logger.record("hparams", HParam(self.hparam_dict(), metric_dict), exclude=TENSORBOARD_ONLY)

    def on_step(self) -> bool:
        # Nothing to do once training has started.
        return True

    def _on_step(self) -> bool:
        return True


class EpisodesToThresholdCallback(BaseCallback):
    """Logs the paper's sample-efficiency metric: episodes until the average episode length falls to a threshold.

    After each finished episode, the mean length of the last ``window`` episodes is compared to ``threshold``;
    the first episode count at which it is <= ``threshold`` is kept in ``episodes_to_threshold`` and recorded
    as ``key`` (``rollout/episodes_to_threshold``) at every episode end from then on. The paper averages over 40
    independent rounds; within one run, ``window`` episodes play that part (``window=1``: the first episode that is
    short enough). Episode lengths come from the model's Monitor statistics (``ep_info_buffer``).

    :param threshold: the episode length to reach (600 for MountainCarEnv-v0, 1000 for MazeEnv-v0 in the paper)
    :param window: the number of most recent episodes averaged (>= 1)
    :param stop_on_threshold: stop training once the threshold is reached
    :param key: the logger key
    :param verbose: 0 silent, 1 a message when the threshold is reached
    """

    def __init__(
        self,
        threshold: float,
        window: int = 10,
        stop_on_threshold: bool = False,
        key: str = "rollout/episodes_to_threshold",
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose=verbose)
        self.threshold = check_real("threshold", threshold, -math.inf, math.inf, low_open=True, high_open=True)
        self.window = check_int("window", window, 1)
        self.stop_on_threshold = bool(stop_on_threshold)
        self.key = key
        self.episodes_to_threshold: int | None = None
        self._recent: list[float] = []
        self._episodes_seen = 0
        self._warned = False

    def _init_callback(self) -> None:
        episodes = int(getattr(self.model, "_episode_num", 0))
        if episodes < self._episodes_seen:
            # learn(reset_num_timesteps=True) restarted the episode count: so does the metric
            self.episodes_to_threshold, self._recent = None, []
        self._episodes_seen = episodes

    def on_step(self) -> bool:
        # Hot path: nothing to do unless an episode ended on this step.
        self.n_calls += 1
        if self.model._episode_num == self._episodes_seen:
            return True
        self.num_timesteps = self.model.num_timesteps
        return self._on_step()

    def _on_step(self) -> bool:
        episodes = int(self.model._episode_num)
        new = episodes - self._episodes_seen
        buffer = self.model.ep_info_buffer or ()
        lengths = [float(info["l"]) for info in islice(buffer, max(len(buffer) - new, 0), None)]
        if len(lengths) < new and not self._warned:
            warnings.warn(
                f"{type(self).__name__}: {new - len(lengths)} episode lengths were not in the model's "
                "ep_info_buffer; the count may be early",
                stacklevel=2,
            )
            self._warned = True
        first = self._episodes_seen + new - len(lengths)
        self._episodes_seen = episodes
        for index, length in enumerate(lengths, start=first + 1):
            self._recent.append(length)
            if len(self._recent) > self.window:
                del self._recent[0]
            reached = len(self._recent) == self.window and sum(self._recent) / self.window <= self.threshold
            if self.episodes_to_threshold is None and reached:
                self.episodes_to_threshold = index
                if self.verbose >= 1:
                    print(
                        f"Average length of the last {self.window} episodes <= {self.threshold:g} "
                        f"after {index} episodes ({self.num_timesteps} timesteps)"
                    )
        if self.episodes_to_threshold is not None:
            self.logger.record(self.key, self.episodes_to_threshold)
            if self.stop_on_threshold:
                return False
        return True


class ModelCheckpointCallback(PeriodicCallback):
    """Saves the model to one file every ``freq`` calls (atomically, replacing the previous checkpoint).

    Unlike SB3's ``CheckpointCallback`` (one new file per checkpoint, a test on every call), this keeps one file, the
    latest state: a crash or a kill loses at most ``freq`` calls of learning.

    :param path: the checkpoint file
    :param freq: save every ``freq`` calls (one call per ``env.step()``, i.e. ``n_envs`` timesteps)
    :param verbose: 0 silent, 1 a line per checkpoint
    """

    def __init__(self, path: str | Path, freq: int, verbose: int = 0) -> None:
        super().__init__(freq=freq, verbose=verbose)
        self.path = Path(path)
        self.saved_at: int | None = None

    def _on_step(self) -> bool:
        self.model.save(self.path)
        self.saved_at = self.num_timesteps
        if self.verbose >= 1:
            print(f"checkpoint: {self.path} at {self.num_timesteps} timesteps")
        return True


class PeriodicProgressBarCallback(ProgressBarCallback):
    """SB3's progress bar (tqdm + rich), advanced every ``freq`` calls instead of every call.

    :param freq: update the bar every ``freq`` calls (>= 1)
    """

    def __init__(self, freq: int = 1000) -> None:
        super().__init__()
        self.freq = check_int("freq", freq, 1)
        self._shown = 0

    def _on_training_start(self) -> None:
        with warnings.catch_warnings():
            # tqdm flags its rich front end, which SB3's bar uses, as experimental on every bar it draws
            warnings.filterwarnings("ignore", message="rich is experimental")
            super()._on_training_start()
        self._shown = self.model.num_timesteps

    def on_step(self) -> bool:
        self.n_calls += 1
        if self.n_calls % self.freq:
            return True
        return self._on_step()

    def _on_step(self) -> bool:
        now = self.model.num_timesteps
        self.pbar.update(now - self._shown)
        self._shown = now
        return True

    def _on_training_end(self) -> None:
        self._on_step()
        super()._on_training_end()


class LoggingCallbackList(CallbackList):
    """A :class:`CallbackList` that steps its :class:`PeriodicCallback` children through one shared counter.

    On the calls that no child is due, the cost is one increment and one test, however many children there are;
    the children see the same ``n_calls`` as if they were stepped on every call. Children of any other kind are
    stepped on every call (callbacks that only act at training start or end, like :class:`HParamCallback`, never).

    :param callbacks: the callbacks
    """

    def __init__(self, callbacks: list[BaseCallback]) -> None:
        super().__init__(list(callbacks))
        self._set_children(self.callbacks)

    def _set_children(self, callbacks: list[BaseCallback]) -> None:
        self.callbacks = list(callbacks)
        self._stepped = [cb for cb in self.callbacks if not isinstance(cb, HParamCallback)]
        periodic = all(isinstance(cb, PeriodicCallback) for cb in self._stepped)
        self._gate = math.gcd(*(cb.freq for cb in self._stepped)) if periodic and self._stepped else 1  # type: ignore[attr-defined]
        if not self._stepped:
            self._gate = 2**62

    def on_step(self) -> bool:
        self.n_calls += 1
        if self.n_calls % self._gate:
            return True
        self.num_timesteps = self.model.num_timesteps
        go_on = True
        for callback in self._stepped:
            # the child adds one: it then counts calls as if stepped every time
            callback.n_calls = self.n_calls - 1
            go_on = callback.on_step() and go_on
        return go_on


__all__ = [
    "TENSORBOARD_ONLY",
    "EpisodesToThresholdCallback",
    "HParamCallback",
    "LearnerStatsCallback",
    "LoggingCallbackList",
    "ModelCheckpointCallback",
    "PeriodicCallback",
    "PeriodicProgressBarCallback",
    "TreePartitionImageCallback",
    "algorithm_hyperparameters",
]
