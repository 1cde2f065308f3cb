"""Learning curves under the paper's protocol: R rounds (seeds) x E episodes, averaged episode by episode.

Reports, per method, the episode at which the round-averaged episode length first falls to the threshold (the paper's
figure of merit in Figs. 9 and 12), with a 95% bootstrap interval over rounds, plus the tree's average leaf count for
the tree methods (Tables II and IV). Settings come from ``sb3_ertsq/hyperparams/<algo>.yml``.

    python scripts/learning_curves.py --env MountainCarEnv-v0 --algos ertsq treedynaq --rounds 10 --episodes 40
    python scripts/learning_curves.py --quick          # a smoke run CI can afford
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from sb3_ertsq.experiment import ALGORITHMS, PAPER_PROTOCOL, paper_hyperparams, parse_overrides
from sb3_ertsq.experiment.protocol import (
    RoundResult,
    bootstrap_episodes_to_threshold,
    mean_curve_with_ci,
    parallel_map,
    run_round_job,
)


def run_method(
    algo: str, env_id: str, settings: dict[str, Any], rounds: int, episodes: int, seed: int, workers: int
) -> list[RoundResult]:
    """``rounds`` independent rounds (seeds seed, seed+1, ...), in ``workers`` processes."""
    max_steps = PAPER_PROTOCOL[env_id].max_episode_steps
    jobs = [(algo, env_id, settings, episodes, seed + k, max_steps) for k in range(rounds)]
    return parallel_map(run_round_job, jobs, workers)


def summarize(algo: str, results: list[RoundResult], threshold: float) -> dict[str, Any]:
    lengths = np.stack([r.lengths for r in results])
    point, low, high = bootstrap_episodes_to_threshold(lengths, threshold)
    mean, half = mean_curve_with_ci(lengths)
    summary: dict[str, Any] = {
        "algo": algo,
        "rounds": len(results),
        "episodes": lengths.shape[1],
        "episodes_to_threshold": point,
        "ci95": [low, high],
        "mean_curve": mean.tolist(),
        "ci95_half_width": half.tolist(),
    }
    leaves = [r.extra["n_leaves"] for r in results if "n_leaves" in r.extra]
    if leaves:
        summary["mean_leaves"] = float(np.mean(leaves))
    return summary


def format_table(env_id: str, summaries: list[dict[str, Any]], threshold: float) -> str:
    lines = [
        f"| method | episodes to ≤ {threshold:g} steps | 95% CI | mean leaves | rounds × episodes |",
        "|---|---|---|---|---|",
    ]
    for s in summaries:
        never = s["episodes_to_threshold"] > s["episodes"]
        point = f"> {s['episodes']}" if never else f"{s['episodes_to_threshold']:.0f}"
        low, high = s["ci95"]
        upper = f"> {s['episodes']}" if high > s["episodes"] else f"{high:.0f}"
        leaves = f"{s['mean_leaves']:.1f}" if "mean_leaves" in s else "–"
        lines.append(f"| {s['algo']} | {point} | [{low:.0f}, {upper}] | {leaves} | {s['rounds']} × {s['episodes']} |")
    return f"{env_id}\n\n" + "\n".join(lines)


def plot(env_id: str, summaries: list[dict[str, Any]], threshold: float, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=110)
    for s in summaries:
        mean, half = np.asarray(s["mean_curve"]), np.asarray(s["ci95_half_width"])
        episodes = np.arange(1, mean.size + 1)
        ax.plot(episodes, mean, label=s["algo"], lw=1.4)
        ax.fill_between(episodes, mean - half, mean + half, alpha=0.2)
    ax.axhline(threshold, color="k", ls=":", lw=1)
    ax.set_xlabel("episode")
    ax.set_ylabel(f"steps per episode (mean of {summaries[0]['rounds']} rounds, 95% CI)")
    ax.set_title(env_id)
    ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="MountainCarEnv-v0", choices=sorted(PAPER_PROTOCOL))
    parser.add_argument("--algos", nargs="+", default=["ertsq"], choices=sorted(ALGORITHMS))
    parser.add_argument("--rounds", type=int, default=10, help="independent seeds (the paper: 40)")
    parser.add_argument("--episodes", type=int, default=None, help="episodes per round (default: the paper's)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first round")
    parser.add_argument("--workers", type=int, default=2, help="processes (rounds run in parallel)")
    parser.add_argument("-p", "--param", action="append", default=[], help="hyperparameter override key=value")
    parser.add_argument("--output", type=Path, default=None, help="write <output>.json, .md and .png")
    parser.add_argument("--quick", action="store_true", help="2 rounds x 3 episodes: a smoke run")
    args = parser.parse_args(argv)
    protocol = PAPER_PROTOCOL[args.env]
    rounds, episodes = (2, 3) if args.quick else (args.rounds, args.episodes or protocol.episodes)
    overrides = parse_overrides(args.param)
    summaries = []
    for algo in args.algos:
        start = time.perf_counter()
        results = run_method(
            algo, args.env, paper_hyperparams(algo, args.env, overrides), rounds, episodes, args.seed, args.workers
        )
        summary = summarize(algo, results, protocol.threshold)
        summary["seconds"] = time.perf_counter() - start
        summaries.append(summary)
        print(
            f"{algo}: episodes to threshold {summary['episodes_to_threshold']:.0f} "
            f"(95% CI {summary['ci95'][0]:.0f}-{summary['ci95'][1]:.0f}), {summary['seconds']:.1f} s",
            flush=True,
        )
    table = format_table(args.env, summaries, protocol.threshold)
    print(table)
    if args.output is not None:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        args.output.with_suffix(".json").write_text(json.dumps({"env": args.env, "command": sys.argv, "summaries": summaries}))
        args.output.with_suffix(".md").write_text(table + "\n")
        plot(args.env, summaries, protocol.threshold, args.output.with_suffix(".png"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
