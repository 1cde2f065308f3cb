"""Which logging callbacks an algorithm runs without being asked: the one place that decides it.

``learn()`` of every algorithm passes the user's callback through :func:`attach_default_callbacks`, which adds a
:class:`DefaultLoggingCallbacks`; the training command line passes its own, with its frequencies and extra
hyperparameters. When training starts (and the logger is configured) it runs :func:`default_logging_callbacks`:

- nothing when the model's logger writes nowhere;
- :class:`~sb3_ertsq.callbacks.LearnerStatsCallback` when the model plans, replays or has a tree model;
- with TensorBoard, :class:`~sb3_ertsq.callbacks.HParamCallback`, and
  :class:`~sb3_ertsq.callbacks.TreePartitionImageCallback` when the model has a tree over a 2-D state space.

A callback of the same class that the user passed replaces the default one.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback, EventCallback, ProgressBarCallback
from stable_baselines3.common.logger import TensorBoardOutputFormat
from stable_baselines3.common.type_aliases import MaybeCallback

from sb3_ertsq.callbacks.metrics import HParamCallback, LearnerStatsCallback, LoggingCallbackList
from sb3_ertsq.callbacks.partition import TreePartitionImageCallback
from sb3_ertsq.callbacks.training import PeriodicProgressBarCallback


def logger_writes(model: BaseAlgorithm) -> bool:
    """Whether the model's logger writes anywhere (stdout with ``verbose >= 1``, TensorBoard, files)."""
    return bool(getattr(model.logger, "output_formats", None))


def logger_writes_tensorboard(model: BaseAlgorithm) -> bool:
    """Whether the model's logger writes TensorBoard event files (``tensorboard_log`` set, or a custom logger)."""
    return any(isinstance(fmt, TensorBoardOutputFormat) for fmt in getattr(model.logger, "output_formats", ()))


def default_logging_callbacks(
    model: BaseAlgorithm,
    stats_freq: int = 1000,
    image_freq: int = 10_000,
    hparams: dict[str, Any] | None = None,
) -> list[BaseCallback]:
    """The logging callbacks for the model and its logger as they are now (the module docstring says which).

    :param model: the algorithm, with its logger configured (as in ``_setup_learn``)
    :param stats_freq: the ``log_freq`` of :class:`~sb3_ertsq.callbacks.LearnerStatsCallback`
    :param image_freq: the ``freq`` of :class:`~sb3_ertsq.callbacks.TreePartitionImageCallback`
    :param hparams: extra entries for :class:`~sb3_ertsq.callbacks.HParamCallback` (env id, seed, ...)
    """
    if not logger_writes(model):
        return []
    anything: Any = model
    has_tree = hasattr(anything, "tree_model")
    callbacks: list[BaseCallback] = []
    if has_tree or hasattr(anything, "experience_table") or getattr(anything, "planning_steps", None) is not None:
        callbacks.append(LearnerStatsCallback(log_freq=stats_freq))
    if logger_writes_tensorboard(model):
        callbacks.append(HParamCallback(hparams=hparams))
        grid = getattr(anything, "grid", None)
        if has_tree and grid is not None and grid.n_dims == 2:
            callbacks.append(TreePartitionImageCallback(freq=image_freq))
    return callbacks


class DefaultLoggingCallbacks(LoggingCallbackList):
    """The :func:`default_logging_callbacks` of the model, chosen when training starts, stepped as one list.

    :param stats_freq: the ``log_freq`` of :class:`~sb3_ertsq.callbacks.LearnerStatsCallback`
    :param image_freq: the ``freq`` of :class:`~sb3_ertsq.callbacks.TreePartitionImageCallback`
    :param hparams: extra entries for :class:`~sb3_ertsq.callbacks.HParamCallback`
    :param exclude: callback classes to leave out (the user passed callbacks of these classes)
    """

    def __init__(
        self,
        stats_freq: int = 1000,
        image_freq: int = 10_000,
        hparams: dict[str, Any] | None = None,
        exclude: Iterable[type] = (),
    ) -> None:
        super().__init__([])
        self.stats_freq = stats_freq
        self.image_freq = image_freq
        self.hparams = hparams
        self.exclude = set(exclude)

    def _init_callback(self) -> None:
        chosen = default_logging_callbacks(self.model, self.stats_freq, self.image_freq, self.hparams)
        self._set_children([cb for cb in chosen if not any(issubclass(kind, type(cb)) for kind in self.exclude)])
        super()._init_callback()


def _iter_callbacks(callback: Any) -> Iterable[BaseCallback]:
    """Every callback in ``callback``, through lists, CallbackLists and EventCallbacks' children."""
    if callback is None:
        return
    if isinstance(callback, (list, tuple)):
        for item in callback:
            yield from _iter_callbacks(item)
        return
    if not isinstance(callback, BaseCallback):
        return
    yield callback
    # (the children of a DefaultLoggingCallbacks are its own choice, made again at every training start)
    if isinstance(callback, CallbackList) and not isinstance(callback, DefaultLoggingCallbacks):
        yield from _iter_callbacks(callback.callbacks)
    if isinstance(callback, EventCallback):
        yield from _iter_callbacks(callback.callback)


def attach_default_callbacks(model: BaseAlgorithm, callback: MaybeCallback, progress_bar: bool = False) -> MaybeCallback:
    """``callback`` plus the :func:`default_logging_callbacks` whose kind it does not already contain.

    A callback of the same class anywhere in ``callback`` (a list, a CallbackList, an EventCallback's child) replaces
    the default one: pass e.g. ``LearnerStatsCallback(log_freq=100)`` to log more often. The defaults are stepped
    through one :class:`DefaultLoggingCallbacks` (one the caller passed is used instead, with its settings).

    :param model: the algorithm, with its logger configured
    :param callback: what the user passed to ``learn(callback=...)``
    :param progress_bar: add a :class:`~sb3_ertsq.callbacks.PeriodicProgressBarCallback` (SB3's bar updates tqdm
        on every call; this one every 1000 calls)
    :return: the callback(s) for ``BaseAlgorithm._init_callback`` (called with ``progress_bar=False``)
    """
    found = list(_iter_callbacks(callback))
    present = {type(cb) for cb in found}
    extra: list[BaseCallback] = []
    chosen = [cb for cb in found if isinstance(cb, DefaultLoggingCallbacks)]
    for defaults in chosen:
        defaults.exclude |= present - {DefaultLoggingCallbacks}
    if not chosen and default_logging_callbacks(model):
        extra.append(DefaultLoggingCallbacks(exclude=present))
    if progress_bar and not any(issubclass(kind, ProgressBarCallback) for kind in present):
        extra.append(PeriodicProgressBarCallback())
    if not extra:
        return callback
    if callback is None:
        return extra[0] if len(extra) == 1 else extra
    if isinstance(callback, list):
        return [*callback, *extra]
    if not isinstance(callback, BaseCallback):
        callback = ConvertCallback(callback)
    return [callback, *extra]
