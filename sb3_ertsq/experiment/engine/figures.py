"""The report's plots: learning curves with a paired-difference panel, paired differences per metric, and
performance profiles across envs (matplotlib, written as PNG)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from sb3_ertsq.experiment.engine.results import Comparison, EnvRecords
from sb3_ertsq.experiment.engine.spec import ExperimentSpec
from sb3_ertsq.experiment.stats import performance_profile


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: Path) -> str:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path)
    _pyplot().close(fig)
    return str(path)


def _band(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean over the rows and the half-width of its 95% normal interval."""
    mean = values.mean(axis=0)
    if values.shape[0] < 2:
        return mean, np.zeros_like(mean)
    return mean, 1.96 * values.std(axis=0, ddof=1) / np.sqrt(values.shape[0])


def _running_mean(rows: np.ndarray, window: int) -> np.ndarray:
    """Each row's trailing mean over ``window`` episodes (shorter at the start)."""
    if window <= 1:
        return rows
    sums = np.cumsum(rows, axis=1)
    out = sums.copy()
    out[:, window:] = sums[:, window:] - sums[:, :-window]
    counts = np.minimum(np.arange(1, rows.shape[1] + 1), window)
    return out / counts


def plot_curves(spec: ExperimentSpec, env_records: EnvRecords, reference: str, path: Path) -> str:
    """Left: each method's mean episode length per episode (log scale, 95% band). Right: each method's per-episode
    difference from ``reference`` on the same seeds (mean over seeds, 95% band): below 0 is fewer steps."""
    plt = _pyplot()
    env = env_records.env
    fig, (curves, paired) = plt.subplots(1, 2, figsize=(13, 4.8), dpi=110)
    base = env_records.lengths(reference) if reference in env_records.by_method else None
    window = max(1, len(env_records.by_method[reference][0]["lengths"]) // 40) if base is not None else 1
    for method in env_records.by_method:
        lengths = env_records.lengths(method)
        episodes = np.arange(1, lengths.shape[1] + 1)
        mean, half = _band(lengths)
        line = curves.plot(episodes, mean, lw=1.2, label=method)[0]
        curves.fill_between(episodes, np.maximum(mean - half, 1.0), mean + half, color=line.get_color(), alpha=0.15, lw=0)
        if base is not None and method != reference:
            diff_mean, diff_half = _band(_running_mean(lengths - base, window))
            paired.plot(episodes, diff_mean, lw=1.1, color=line.get_color(), label=method)
            paired.fill_between(
                episodes, diff_mean - diff_half, diff_mean + diff_half, color=line.get_color(), alpha=0.15, lw=0
            )
    if env.threshold is not None:
        curves.axhline(env.threshold, color="k", ls=":", lw=1)
    curves.set_yscale("log")
    curves.set_xlabel("episode")
    curves.set_ylabel(f"steps per episode (mean of {len(env_records.seeds)} seeds, 95% band)")
    curves.legend(fontsize=7)
    curves.grid(alpha=0.3)
    paired.axhline(0, color="k", lw=0.8)
    paired.set_xlabel("episode")
    paired.set_ylabel(f"method - {reference}, same seeds (running mean of {window} episodes)")
    paired.set_yscale("symlog", linthresh=10)
    paired.grid(alpha=0.3)
    fig.suptitle(f"{spec.name}: {env.env_id}")
    return _save(fig, path)


def plot_paired(
    spec: ExperimentSpec,
    env_records: EnvRecords,
    comparisons: Mapping[str, tuple[str, bool, list[Comparison]]],
    reference: str,
    path: Path,
) -> str:
    """One panel per metric: every method's paired difference from ``reference`` with its 95% interval."""
    plt = _pyplot()
    fig, axes = plt.subplots(
        1, len(comparisons), figsize=(4.6 * len(comparisons), 0.45 * len(env_records.by_method) + 1.6), dpi=110, squeeze=False
    )
    for ax, (key, (_, higher, rows)) in zip(axes[0], comparisons.items(), strict=True):
        for y, c in enumerate(rows):
            d = c.difference
            color = {"better": "#2a7d2a", "worse": "#b03030"}.get(c.verdict, "#555555")
            # a pooled statistic's point may lie outside its percentile interval: the bar then starts at the point
            below, above = max(0.0, d.mean - d.low), max(0.0, d.high - d.mean)
            ax.errorbar(d.mean, y, xerr=[[below], [above]], fmt="o", color=color, capsize=3)
        ax.axvline(0, color="k", lw=0.8)
        ax.set_yticks(range(len(rows)), [c.method for c in rows], fontsize=8)
        ax.set_title(f"{key}: {'higher' if higher else 'lower'} is better", fontsize=9)
        ax.set_xlabel(f"method - {reference} (95% CI)", fontsize=8)
        ax.grid(alpha=0.3, axis="x")
    fig.suptitle(f"{spec.name}: {env_records.env.env_id}, paired on {len(env_records.seeds)} seeds", fontsize=10)
    return _save(fig, path)


def plot_profiles(scores: Mapping[str, Mapping[str, np.ndarray]], path: Path) -> str:
    """rliable's performance profiles: the share of each method's runs (all envs) with a normalized score above τ."""
    plt = _pyplot()
    taus = np.linspace(0, 1, 101)
    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=110)
    for method, by_env in scores.items():
        ax.plot(taus, performance_profile(by_env, taus), lw=1.3, label=method)
    ax.set_xlabel("normalized score τ (1: the env's best run)")
    ax.set_ylabel("fraction of runs with score > τ")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return _save(fig, path)
