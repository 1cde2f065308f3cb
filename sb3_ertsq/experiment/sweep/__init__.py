"""Hyperparameter sweeps with Optuna (docs/sweeps.md): samplers, storages, the study and its outputs."""

from sb3_ertsq.experiment.sweep.study import *  # noqa: F403
