"""Statistics for methods compared on shared seeds: paired differences, paired tests with Holm's correction, and
aggregates across envs in the style of rliable (Agarwal et al., *Deep RL at the Edge of the Statistical Precipice*,
NeurIPS 2021).

Two methods run on the same seeds are compared seed by seed: the paired difference has far less spread than either
method's scores when the seed drives both (the same starts, the same exploration draws early on), so it says more
than whether two separately bootstrapped intervals overlap. Across envs, scores are aggregated by the interquartile
mean (IQM) of all runs, with a bootstrap that resamples runs within each env (stratified), and by the probability
that a run of one method beats a run of the other on the same env.

scipy does the tests where it has them (``scipy.stats.wilcoxon``, ``scipy.stats.trim_mean``,
``scipy.stats.mannwhitneyu``); the paired bootstrap is the one the reports' scripts use
(``sb3_ertsq.experiment.protocol.paired_interval``); Holm's step-down correction and the stratified resampling
are a few lines here. scipy is imported on first use (``pip install "sb3-ertsq[experiments]"``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from sb3_ertsq.experiment.protocol import paired_interval

# One score per run (or per seed): a sequence or a 1-D array.
Scores = Sequence[float] | np.ndarray
CONFIDENCE = 0.95
RESAMPLES = 10_000


def _scipy_stats() -> Any:
    try:
        from scipy import stats
    except ImportError as error:  # pragma: no cover - the extra is installed wherever the tests run
        raise ImportError('sb3_ertsq.experiment.stats needs scipy: pip install "sb3-ertsq[experiments]"') from error
    return stats


def _paired(first: Scores, second: Scores) -> np.ndarray:
    a, b = np.asarray(first, dtype=np.float64), np.asarray(second, dtype=np.float64)
    if a.ndim != 1 or a.shape != b.shape or a.size < 2:
        raise ValueError(
            f"paired scores are two 1-D sequences of the same length >= 2 (one score per shared seed), got shapes "
            f"{a.shape} and {b.shape}"
        )
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ValueError("paired scores must be finite")
    return a - b


@dataclass(frozen=True)
class PairedDifference:
    """The per-seed differences of two methods' scores (first - second): their mean, its bootstrap interval, the
    seeds on which the first is better, and the Wilcoxon signed-rank test's two-sided p-value."""

    mean: float
    low: float
    high: float
    better: int
    n: int
    p_value: float


def paired_difference(first: Scores, second: Scores, seed: int = 0, confidence: float = CONFIDENCE) -> PairedDifference:
    """Compare two methods' scores on the same seeds (``first[i]`` and ``second[i]`` from seed i).

    The interval is the percentile bootstrap of the mean difference, resampling seeds (the project's one
    implementation, ``sb3_ertsq.experiment.protocol.paired_interval``, which the reports' scripts use too);
    the p-value is the two-sided Wilcoxon signed-rank test of the differences (1.0 when every difference is 0).
    """
    stats = _scipy_stats()
    differences = _paired(first, second)
    low, high = paired_interval(differences, np.random.default_rng(seed), RESAMPLES, confidence)
    if np.all(differences == 0):
        p_value = 1.0
    else:
        p_value = float(stats.wilcoxon(differences, zero_method="zsplit").pvalue)
    return PairedDifference(float(differences.mean()), low, high, int((differences > 0).sum()), int(differences.size), p_value)


def paired_statistic_difference(
    first: np.ndarray,
    second: np.ndarray,
    statistic: Callable[[np.ndarray], np.ndarray],
    seed: int = 0,
    resamples: int = 2_000,
    confidence: float = CONFIDENCE,
) -> PairedDifference:
    """Compare two methods by a statistic of all their seeds at once (the paper's first crossing of the mean curve),
    keeping the seeds paired: ``first[i]`` and ``second[i]`` are seed i's rows.

    ``statistic`` maps an array (..., seeds, ...) of rows to one value per leading index (vectorized). The interval
    resamples seeds with replacement, the same seeds for both methods (a paired bootstrap); the p-value is a paired
    permutation test: under "no difference" the two rows of a seed are exchangeable, so each resample swaps them on
    a random half of the seeds; p = (1 + #{|Δ*| >= |Δ|}) / (1 + resamples). The rows on which the first method is
    better are not defined for a pooled statistic: ``better`` is -1.
    """
    a, b = np.asarray(first, dtype=np.float64), np.asarray(second, dtype=np.float64)
    if a.shape != b.shape or a.ndim < 2 or a.shape[0] < 2:
        raise ValueError(f"paired rows: two arrays of the same shape (seeds >= 2, ...), got {a.shape} and {b.shape}")
    observed = float(statistic(a[None])[0] - statistic(b[None])[0])
    rng = np.random.default_rng(seed)
    n = a.shape[0]
    boots, swaps = [], []
    for start in range(0, resamples, 100):  # 100 resamples at a time: (100, seeds, episodes) stays small
        size = min(100, resamples - start)
        index = rng.integers(n, size=(size, n))
        boots.append(statistic(a[index]) - statistic(b[index]))
        mask = rng.random((size, n)) < 0.5
        mask = mask.reshape(mask.shape + (1,) * (a.ndim - 1))
        swaps.append(statistic(np.where(mask, b[None], a[None])) - statistic(np.where(mask, a[None], b[None])))
    tail = (1 - confidence) / 2 * 100
    draws = np.concatenate(boots)
    null = np.concatenate(swaps)
    p_value = float((1 + np.sum(np.abs(null) >= abs(observed) - 1e-12)) / (1 + null.size))
    low, high = np.percentile(draws, [tail, 100 - tail])
    return PairedDifference(observed, float(low), float(high), -1, n, min(1.0, p_value))


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values for the comparisons of one table (family-wise error at most the level)."""
    p = np.asarray(p_values, dtype=np.float64)
    if p.ndim != 1 or np.any((p < 0) | (p > 1)) or not np.all(np.isfinite(p)):
        raise ValueError(f"p-values are a 1-D sequence in [0, 1], got {list(p_values)!r}")
    order = np.argsort(p, kind="stable")
    m = p.size
    adjusted = np.empty(m)
    running = 0.0
    for rank, index in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[index]))
        adjusted[index] = running
    return adjusted.tolist()


# ---------------------------------------------------------------------------------------------- across envs
def _runs_by_env(scores: Mapping[str, Scores]) -> dict[str, np.ndarray]:
    if not scores:
        raise ValueError("scores by env: give at least one env")
    out = {}
    for env, values in scores.items():
        array = np.asarray(values, dtype=np.float64)
        if array.ndim != 1 or array.size == 0 or not np.all(np.isfinite(array)):
            raise ValueError(f"{env}: a non-empty 1-D sequence of finite scores (one per run), got {values!r}")
        out[env] = array
    return out


def iqm(scores: Scores) -> float:
    """The interquartile mean: the mean of the middle 50% of the scores (``scipy.stats.trim_mean(x, 0.25)``)."""
    return float(_scipy_stats().trim_mean(np.asarray(scores, dtype=np.float64), 0.25))


@dataclass(frozen=True)
class Aggregate:
    """An aggregate of runs across envs and its stratified-bootstrap interval."""

    value: float
    low: float
    high: float


def iqm_across_envs(
    scores: Mapping[str, Scores], seed: int = 0, confidence: float = CONFIDENCE, resamples: int = RESAMPLES
) -> Aggregate:
    """The IQM of every run of every env (scores normalized per env beforehand, so that envs are comparable), with
    the percentile interval of a bootstrap that resamples runs within each env (rliable's stratified bootstrap)."""
    runs = _runs_by_env(scores)
    value = iqm(np.concatenate(list(runs.values())))
    rng = np.random.default_rng(seed)
    draws = np.empty(resamples)
    for k in range(resamples):
        draws[k] = iqm(np.concatenate([rng.choice(values, size=values.size, replace=True) for values in runs.values()]))
    tail = (1 - confidence) / 2 * 100
    return Aggregate(value, float(np.percentile(draws, tail)), float(np.percentile(draws, 100 - tail)))


def probability_of_improvement(first: Mapping[str, Scores], second: Mapping[str, Scores]) -> float:
    """P(a run of ``first`` scores above a run of ``second`` on the same env), ties counting half, averaged over
    envs: the Mann-Whitney U statistic over n*m per env (``scipy.stats.mannwhitneyu``)."""
    a, b = _runs_by_env(first), _runs_by_env(second)
    if set(a) != set(b):
        raise ValueError(f"the two methods' envs differ: {sorted(a)} and {sorted(b)}")
    stats = _scipy_stats()
    shares = [stats.mannwhitneyu(a[env], b[env]).statistic / (a[env].size * b[env].size) for env in a]
    return float(np.mean(shares))


def performance_profile(scores: Mapping[str, Scores], thresholds: Scores) -> np.ndarray:
    """The share of all runs (every env's, normalized) that score above each threshold τ (rliable's run-score
    distribution)."""
    runs = np.concatenate(list(_runs_by_env(scores).values()))
    return np.array([float((runs > tau).mean()) for tau in thresholds])


__all__ = [
    "Aggregate",
    "PairedDifference",
    "holm",
    "iqm",
    "iqm_across_envs",
    "paired_difference",
    "paired_statistic_difference",
    "performance_profile",
    "probability_of_improvement",
]
