"""SB3 callbacks of the package: the learners' own metrics, the tree's partition as an image, training helpers, and
the one place that decides which logging callbacks ``learn()`` attaches by itself.

Every class is a plain :class:`~stable_baselines3.common.callbacks.BaseCallback`: pass it to ``learn(callback=...)``
alone, in a list or in a :class:`~stable_baselines3.common.callbacks.CallbackList`, next to SB3's own callbacks.

- ``sb3_ertsq.callbacks.metrics``: :class:`LearnerStatsCallback`, :class:`HParamCallback`, the periodic base;
- ``sb3_ertsq.callbacks.partition``: :class:`TreePartitionImageCallback` and the partition's pictures;
- ``sb3_ertsq.callbacks.training``: :class:`EpisodesToThresholdCallback`, :class:`ModelCheckpointCallback`,
  ``PeriodicProgressBarCallback``;
- ``sb3_ertsq.callbacks.defaults``: :func:`default_logging_callbacks`, what ``learn()`` adds without being asked.

Every name is importable from ``sb3_ertsq.callbacks`` itself.
"""

from sb3_ertsq.callbacks.defaults import DefaultLoggingCallbacks, attach_default_callbacks, default_logging_callbacks
from sb3_ertsq.callbacks.metrics import (
    TENSORBOARD_ONLY,
    HParamCallback,
    LearnerStatsCallback,
    LoggingCallbackList,
    PeriodicCallback,
    algorithm_hyperparameters,
)
from sb3_ertsq.callbacks.partition import PartitionRenderer, TreePartitionImageCallback, render_partition
from sb3_ertsq.callbacks.training import EpisodesToThresholdCallback, ModelCheckpointCallback, PeriodicProgressBarCallback

__all__ = [
    "TENSORBOARD_ONLY",
    "DefaultLoggingCallbacks",
    "EpisodesToThresholdCallback",
    "HParamCallback",
    "LearnerStatsCallback",
    "LoggingCallbackList",
    "ModelCheckpointCallback",
    "PartitionRenderer",
    "PeriodicCallback",
    "PeriodicProgressBarCallback",
    "TreePartitionImageCallback",
    "algorithm_hyperparameters",
    "attach_default_callbacks",
    "default_logging_callbacks",
    "render_partition",
]
