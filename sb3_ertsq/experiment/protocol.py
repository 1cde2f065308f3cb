"""The paper's evaluation protocol: R rounds (independent seeds) of E episodes, averaged episode by episode.

The paper's figure of merit (Figs. 9 and 12) is the number of episodes until the R-round average episode length
falls to a threshold (600 steps for the mountain car, 1000 for the maze). This module runs rounds through the public
API (``learn`` with a callback that records Monitor's episode statistics), and computes that number with a 95%
bootstrap confidence interval over rounds.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from sb3_ertsq.callbacks.periods import NEVER
from sb3_ertsq.experiment.registry import algorithm_class


class EpisodeRecorder(BaseCallback):
    """Records every finished episode's length and return; stops learning after ``max_episodes``.

    :param max_episodes: stop after this many episodes (None: never)
    """

    def __init__(self, max_episodes: int | None = None) -> None:
        super().__init__()
        self.max_episodes = max_episodes
        self.lengths: list[int] = []
        self.returns: list[float] = []

    def _on_step(self) -> bool:
        infos = self.locals["infos"]
        for k in np.flatnonzero(self.locals["dones"]):
            episode = infos[k].get("episode")
            if episode is not None:
                self.lengths.append(int(episode["l"]))
                self.returns.append(float(episode["r"]))
        return self.max_episodes is None or len(self.lengths) < self.max_episodes

    def calls_until_due(self) -> int:
        """Only episode ends matter: ``learn()`` may run the steps between them in chunks (sb3_ertsq.callbacks.periods)."""
        return NEVER


@dataclass
class RoundResult:
    """One round: per-episode lengths and returns, plus model statistics at the end (e.g. tree leaves)."""

    lengths: np.ndarray
    returns: np.ndarray
    extra: dict[str, float] = field(default_factory=dict)


def run_round(
    algo: str, env_id: str, hyperparams: dict[str, Any], n_episodes: int, seed: int, max_episode_steps: int
) -> RoundResult:
    """Learn one round of ``n_episodes`` episodes with a fresh ``algo`` (an ``--algo`` key) model seeded ``seed``."""
    model = algorithm_class(algo)(env_id, seed=seed, **hyperparams)
    recorder = EpisodeRecorder(max_episodes=n_episodes)
    model.learn(n_episodes * max_episode_steps, callback=recorder, log_interval=None)
    extra: dict[str, float] = {}
    tree: Any = getattr(model, "tree_model", None)
    if tree is not None:
        extra["n_leaves"] = float(tree.n_leaves)
        extra["depth"] = float(tree.depth)
    return RoundResult(
        np.asarray(recorder.lengths[:n_episodes], dtype=np.float64),
        np.asarray(recorder.returns[:n_episodes], dtype=np.float64),
        extra,
    )


def episodes_to_threshold(mean_lengths: np.ndarray, threshold: float) -> int | None:
    """The first episode (1-based) at which the averaged episode length is <= threshold; None if never."""
    below = np.flatnonzero(np.asarray(mean_lengths) <= threshold)
    return int(below[0]) + 1 if below.size else None


def bootstrap_episodes_to_threshold(
    lengths: np.ndarray, threshold: float, n_resamples: int = 2000, seed: int = 0
) -> tuple[float, float, float]:
    """Episodes-to-threshold of the round average, with a 95% percentile-bootstrap interval over rounds.

    ``lengths`` has shape (rounds, episodes). A resample whose average never reaches the threshold counts as
    ``episodes + 1`` (censored), so the upper bound may read "more than the episodes run".
    """
    lengths = np.asarray(lengths, dtype=np.float64)
    n_rounds, n_episodes = lengths.shape
    point = episodes_to_threshold(lengths.mean(axis=0), threshold)
    rng = np.random.default_rng(seed)
    draws = np.empty(n_resamples)
    for k in range(n_resamples):
        sample = lengths[rng.integers(n_rounds, size=n_rounds)].mean(axis=0)
        hit = episodes_to_threshold(sample, threshold)
        draws[k] = n_episodes + 1 if hit is None else hit
    low, high = np.percentile(draws, [2.5, 97.5])
    return (float(n_episodes + 1) if point is None else float(point)), float(low), float(high)


def mean_curve_with_ci(lengths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-episode mean over rounds and the half-width of its 95% normal-approximation interval."""
    lengths = np.asarray(lengths, dtype=np.float64)
    mean = lengths.mean(axis=0)
    if lengths.shape[0] < 2:
        return mean, np.zeros_like(mean)
    half = 1.96 * lengths.std(axis=0, ddof=1) / np.sqrt(lengths.shape[0])
    return mean, half


# One round: (algo key, env id, settings, episodes, seed, max episode steps).
RoundJob = tuple[str, str, dict[str, Any], int, int, int]
_T = TypeVar("_T")
_R = TypeVar("_R")


def run_round_job(job: RoundJob) -> RoundResult:
    """Run one round described by ``job`` (a module-level function, so a process pool can pickle it)."""
    return run_round(*job)


def paired_interval(
    differences: np.ndarray, rng: np.random.Generator, resamples: int = 10_000, confidence: float = 0.95
) -> tuple[float, float]:
    """The percentile bootstrap interval (95% by default) of the mean of paired differences (one per seed the
    methods share)."""
    tail = round((1 - confidence) / 2 * 100, 10)  # 2.5 exactly for 95%
    means = rng.choice(differences, size=(resamples, differences.size), replace=True).mean(axis=1)
    return float(np.percentile(means, tail)), float(np.percentile(means, 100 - tail))


def parallel_map(
    function: Callable[[_T], _R], jobs: Sequence[_T], workers: int, on_result: Callable[[int, _R], None] | None = None
) -> list[_R]:
    """``[function(job) for job in jobs]`` in ``workers`` forkserver processes (in this process if workers <= 1).

    Jobs are handed out one at a time, so long and short jobs balance; results come back in job order, and
    ``on_result(index, result)`` is called as each one arrives (for progress reports).
    """
    if workers <= 1:
        return _collect(map(function, jobs), on_result)
    with multiprocessing.get_context("forkserver").Pool(workers) as pool:
        return _collect(pool.imap(function, jobs, chunksize=1), on_result)


def _collect(stream: Iterable[_R], on_result: Callable[[int, _R], None] | None) -> list[_R]:
    results: list[_R] = []
    for index, result in enumerate(stream):
        results.append(result)
        if on_result is not None:
            on_result(index, result)
    return results
