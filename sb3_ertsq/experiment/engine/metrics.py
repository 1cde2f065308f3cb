"""The metrics a report compares methods by, one value per run (so that runs on the same seed pair up), plus the
paper's pooled one.

Per run:

- ``auc``: the area under the episode-length curve over the E episodes of an episode budget, divided by E, i.e. the
  mean episode length; lower is better. It weighs every episode, so it does not hinge on one crossing.
- ``final``: the mean episode length of the last k episodes (``final_episodes`` of the spec) of an episode budget
  (lower is better), or the mean return of the last k training episodes of a step budget (higher is better).
- ``evaluation``: the mean return of the greedy evaluation episodes, where the env has ``evaluation_episodes``
  (higher is better).

Pooled over the seeds: ``first_crossing``, the paper's figure of merit (Figs. 9 and 12): the first episode at which
the mean episode length over the seeds is at or below the env's ``threshold``; lower is better. A method whose mean
never gets there counts E + 1 (censored).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from sb3_ertsq.experiment.engine.spec import EnvPlan
from sb3_ertsq.experiment.protocol import episodes_to_threshold


@dataclass(frozen=True)
class Metric:
    """A per-run metric: its key, its title in tables, whether higher is better, and its value for one record."""

    key: str
    title: str
    higher_is_better: bool
    value: Callable[[dict[str, Any], EnvPlan, int], float]


def _auc(record: dict[str, Any], env: EnvPlan, k: int) -> float:
    return float(np.mean(record["lengths"]))


def _final(record: dict[str, Any], env: EnvPlan, k: int) -> float:
    values = record["lengths"] if env.episodes is not None else record["returns"]
    return float(np.mean(values[-k:]))


def _evaluation(record: dict[str, Any], env: EnvPlan, k: int) -> float:
    return float(np.mean(record["evaluation"]))


def metrics_for(env: EnvPlan, final_episodes: int) -> list[Metric]:
    """The per-run metrics that ``env``'s budget and evaluation give."""
    found = []
    if env.episodes is not None:
        found.append(Metric("auc", "mean episode length (area under the curve / E)", False, _auc))
        found.append(Metric("final", f"mean length of the last {final_episodes} episodes", False, _final))
    else:
        found.append(Metric("final", f"mean return of the last {final_episodes} training episodes", True, _final))
    if env.evaluation_episodes:
        found.append(Metric("evaluation", f"greedy return ({env.evaluation_episodes} episodes)", True, _evaluation))
    return found


def first_crossing(lengths: np.ndarray, threshold: float) -> float:
    """The paper's metric on the rows of ``lengths`` (seeds x episodes): the first episode (1-based) at which their
    mean is <= ``threshold``, or E + 1 when it never is."""
    hit = episodes_to_threshold(np.asarray(lengths, dtype=np.float64).mean(axis=0), threshold)
    return float(lengths.shape[1] + 1 if hit is None else hit)


def first_crossing_batch(lengths: np.ndarray, threshold: float) -> np.ndarray:
    """:func:`first_crossing` of many resamples at once: ``lengths`` of shape (resamples, seeds, episodes)."""
    means = np.asarray(lengths, dtype=np.float64).mean(axis=1)
    below = means <= threshold
    n_episodes = means.shape[-1]
    return np.where(below.any(axis=-1), below.argmax(axis=-1) + 1, n_episodes + 1).astype(np.float64)
