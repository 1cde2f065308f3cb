"""SB3 callbacks that log the learners' own metrics: planning, replay, the tree model, the hyperparameters.

Every class here is a plain :class:`~stable_baselines3.common.callbacks.BaseCallback`: pass it to ``learn(callback=...)``
alone, in a list or in a :class:`~stable_baselines3.common.callbacks.CallbackList`, next to SB3's own callbacks.
Values go through the model's SB3 logger (``self.logger.record``) and are written at its next dump, so they land in
every output the logger has (TensorBoard, stdout, csv, ...); images and hyperparameters go to TensorBoard only.

Whenever the model's logger writes somewhere, ``learn()`` of every sb3_ertsq algorithm attaches the callbacks of
:func:`sb3_ertsq.callbacks.defaults.default_logging_callbacks` by itself, so a plain
``ERTSQ("MazeEnv-v0", tensorboard_log="runs").learn(200_000)`` shows the tree, planning and replay curves too.

The learning loop runs at hundreds of thousands of env steps a second and calls the callback on every step, so the
periodic callbacks here override ``on_step`` itself: on most calls it is one increment and one test (about 60 ns).
The default callbacks are stepped through one :class:`LoggingCallbackList`, which shares a single such counter.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import HParam

from sb3_ertsq.callbacks.periods import (
    NEVER,
    EveryFreqCalls,
    calls_until_multiple,
    earliest,
    needs_episode_ends,
    skip_calls,
)
from sb3_ertsq.core.validation import check_int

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


class PeriodicCallback(EveryFreqCalls, BaseCallback):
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

    def calls_until_due(self) -> int:
        return NEVER

    def skip_calls(self, n: int, num_timesteps: int) -> None:
        pass  # on_step does not count either

    def needs_episode_ends(self) -> bool:
        return False

    def _on_step(self) -> bool:
        return True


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

    def calls_until_due(self) -> int | None:
        """The next call shared by ``freq`` of every child, or the first due among children stepped on every call
        (sb3_ertsq.callbacks.periods)."""
        if self._gate > 1:
            return calls_until_multiple(self.n_calls, self._gate)
        return earliest(self._stepped)

    def skip_calls(self, n: int, num_timesteps: int) -> None:
        self.n_calls += n
        if self._gate == 1:
            for callback in self._stepped:
                skip_calls(callback, n, num_timesteps)

    def needs_episode_ends(self) -> bool:
        return any(needs_episode_ends(callback) for callback in self._stepped)
