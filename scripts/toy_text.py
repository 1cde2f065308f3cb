"""QLearning, ERQLearning and DynaQ on gymnasium's toy-text envs: tuned by ``sb3-ertsq sweep``, then evaluated on
held-out seeds against each env's exact optimum.

``tune``: one study per (method, env) of ``--n-trials`` trials (TPE after ``--n-startup-trials`` random ones, the
median pruner, trial seeds 0..n-1), each trial learning for the env's budget and scored by the mean greedy return of
the env's evaluation episodes; DynaQ also searches its model (``transition_model``: Algorithm 1's last-seen one or
the sample model). The best trial of each study becomes the env's entry of ``sb3_ertsq/hyperparams/<algo>.yml``
(between ``# begin: tuned <env>`` and ``# end: tuned <env>``).

``evaluate``: each entry learns from ``--seeds`` seeds from 2000 (no trial used them) up to the budget; at every
checkpoint its greedy policy's expected return within the time limit is computed exactly
(``sb3_ertsq.experiment.exact``: from the env's transition table, or Blackjack's rules), so a figure carries the
seeds' spread only, no evaluation noise. The page gets each env's optimum, the final returns, the steps to come
within 5% of the optimum, the paired differences against QLearning (same seeds), and the learning curves.

    python scripts/toy_text.py tune        # 15 studies of 20 trials, 2 at a time (about 20 minutes on 2 cores)
    python scripts/toy_text.py evaluate    # 20 seeds x 15 entries; writes docs/toy-text.md and docs/img/toy_text_curves.png
    python scripts/toy_text.py --quick     # both, 2 trials and 2 seeds of 2,000 steps on two envs; printed only

The studies are journal files under ``runs/toy-text/``: rerunning ``tune`` resumes them.
"""

from __future__ import annotations

import argparse
import itertools
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from tune_classic_control import put_entry, run_studies

from sb3_ertsq.experiment import ALGORITHMS
from sb3_ertsq.experiment.exact import exact_model, greedy_policy
from sb3_ertsq.experiment.hyperparams import (
    EXTRA_KEYS,
    default_hyperparams_file,
    load_hyperparams,
    parse_overrides,
    resolve_hyperparams,
)
from sb3_ertsq.experiment.protocol import paired_interval, parallel_map
from sb3_ertsq.experiment.provenance import git_commit, machine
from sb3_ertsq.experiment.report import update_section
from sb3_ertsq.experiment.sweep import SweepSettings, trial_seed

ROOT = Path(__file__).resolve().parents[1]
HYPERPARAMS = ROOT / "sb3_ertsq" / "hyperparams"
PAGE = ROOT / "docs" / "toy-text.md"
FIGURE = ROOT / "docs" / "img" / "toy_text_curves.png"
TITLE = "Toy text: FrozenLake, Taxi, CliffWalking, Blackjack"
ALGOS = ("qlearning", "erqlearning", "dynaq")
# the budget of a trial and of an evaluated run, the greedy episodes that score a trial (enough that the standard
# error is small beside the differences between settings: FrozenLake's success rate, Blackjack's +-1 returns), and
# gym.make's arguments: CliffWalking has no time limit, so a greedy policy that walks in circles would never end
# its episode (100 steps)
ENVS: dict[str, dict[str, Any]] = {
    "FrozenLake-v1": {"budget": 100_000, "eval_episodes": 1_000, "env_kwargs": {}},
    "FrozenLake8x8-v1": {"budget": 300_000, "eval_episodes": 500, "env_kwargs": {}},
    "Taxi-v4": {"budget": 100_000, "eval_episodes": 20, "env_kwargs": {}},
    "CliffWalking-v1": {"budget": 50_000, "eval_episodes": 5, "env_kwargs": {"max_episode_steps": 100}},
    "Blackjack-v1": {"budget": 200_000, "eval_episodes": 10_000, "env_kwargs": {}},
}
SEARCH = {"dynaq": {"transition_model": ["last", "sample"]}}
FIRST_SEED = 2000  # the held-out seeds: no trial of the studies (seeds 0 and on) used them
WITHIN = 0.05  # "within 5% of the optimum": a return >= V* - 5% of |V*|


# ---------------------------------------------------------------------------------------------- tune
def study_settings(algo: str, env_id: str, args: argparse.Namespace, root: Path) -> SweepSettings:
    env = ENVS[env_id]
    return SweepSettings(
        algo=algo,
        env=env_id,
        n_trials=args.n_trials,
        max_total_trials=args.n_trials,  # a rerun finishes the study instead of adding to it
        n_timesteps=2_000 if args.quick else env["budget"],
        n_evaluations=args.n_evaluations,
        n_eval_episodes=min(env["eval_episodes"], 20) if args.quick else env["eval_episodes"],
        n_startup_trials=args.n_startup_trials,
        seed=0,
        output_dir=str(root / env_id / (algo + "".join(f"-{k}-{v}" for k, v in sorted(args.fixed.items())))),
        fixed=dict(args.fixed) or None,
        search={k: v for k, v in SEARCH.get(algo, {}).items() if k not in args.fixed} or None,
        env_kwargs=env["env_kwargs"] or None,
    )


def entry_block(summary: dict[str, Any], args: argparse.Namespace) -> str:
    """The best trial's entry (as ``sb3-ertsq sweep`` writes it) under a comment saying where it comes from."""
    written = (Path(summary["output_dir"]) / f"{summary['algo']}.yml").read_text()
    body = "\n".join(line for line in written.splitlines() if not line.startswith("#"))
    env = ENVS[summary["env"]]
    fixed = "".join(f" -p {key}={value}" for key, value in args.fixed.items())
    return (
        f"# Tuned by scripts/toy_text.py tune{fixed} (commit {git_commit()}): {summary['trials']} trials of sb3-ertsq sweep\n"
        f"# (TPE after {args.n_startup_trials} random, median pruner, trial seeds {trial_seed(0, 0)}-"
        f"{trial_seed(0, args.n_trials - 1)}), {env['budget']:,} steps each; best: trial {summary['best_number']} "
        f"(seed {summary['best_seed']}),\n# mean greedy return {summary['best_value']:.4g} over {env['eval_episodes']} "
        "episodes. Evaluated on other seeds in docs/toy-text.md.\n" + body
    )


def tune(args: argparse.Namespace) -> None:
    root = Path(tempfile.mkdtemp(prefix="toy-text-")) if args.quick else ROOT / "runs" / "toy-text"
    # the slowest env first, so that the workers end together
    order = sorted(args.envs, key=lambda env_id: -ENVS[env_id]["budget"] * (10 if env_id == "Blackjack-v1" else 1))
    jobs = [study_settings(algo, env_id, args, root) for env_id in order for algo in args.algos]

    summaries = run_studies(jobs, args.workers, ".4g")
    for summary in summaries:
        block = entry_block(summary, args)
        if args.quick:
            print(block)
        else:
            put_entry(HYPERPARAMS / f"{summary['algo']}.yml", summary["env"], block)


# ---------------------------------------------------------------------------------------------- evaluate
def tuned_entry(algo: str, env_id: str) -> tuple[dict[str, Any], dict[str, Any]]:
    """The constructor arguments and the gym.make arguments of the tuned entry of ``env_id``."""
    entry, notice = load_hyperparams(default_hyperparams_file(algo), env_id)
    if notice is not None:
        raise SystemExit(f"{algo} on {env_id}: {notice} (run scripts/toy_text.py tune first)")
    env_kwargs = dict(entry.get("env_kwargs") or {})
    settings = resolve_hyperparams(ALGORITHMS[algo], entry, {})
    for key in EXTRA_KEYS:
        settings.pop(key, None)
    return settings, env_kwargs


def run_one(job: tuple[str, str, int, int, int, bool]) -> dict[str, Any]:
    """Learn one (method, env, seed) checkpoint by checkpoint; the exact return of its greedy policy at each."""
    algo, env_id, seed, budget, checkpoints, defaults = job
    settings, env_kwargs = ({}, ENVS[env_id]["env_kwargs"]) if defaults else tuned_entry(algo, env_id)
    exact = exact_model(env_id, env_kwargs)
    model = ALGORITHMS[algo](gym.make(env_id, **env_kwargs), seed=seed, **settings)
    steps = [round(budget * k / checkpoints) for k in range(checkpoints + 1)]
    values = [exact.policy_return(greedy_policy(model, exact))]
    start = time.perf_counter()
    with model:
        for done, target in itertools.pairwise(steps):
            model.learn(target - done, reset_num_timesteps=done == 0)
            values.append(exact.policy_return(greedy_policy(model, exact)))
    return {"algo": algo, "env": env_id, "seed": seed, "steps": steps, "values": values,
            "seconds": time.perf_counter() - start, "settings": settings}  # fmt: skip


def steps_within(steps: list[int], values: np.ndarray, target: float) -> int | None:
    """The first checkpoint at which a run's return is within 5% of the optimum (None: not within the budget)."""
    reached = np.flatnonzero(values >= target - 1e-12)
    return steps[int(reached[0])] if reached.size else None


def env_report(env_id: str, runs: list[dict[str, Any]], algos: list[str]) -> tuple[str, dict[str, np.ndarray]]:
    exact = exact_model(env_id, ENVS[env_id]["env_kwargs"])
    optimum = exact.optimum()
    target = optimum.value - WITHIN * abs(optimum.value)
    steps = runs[0]["steps"]
    first = min(r["seed"] for r in runs)
    curves = {algo: np.array([r["values"] for r in runs if r["algo"] == algo]) for algo in algos}
    n = len(next(iter(curves.values())))
    bound = f"; the best time-dependent policy: {optimum.bound:.4g}" if optimum.bound > optimum.value + 1e-9 else ""
    lines = [
        f"### {env_id} (seeds {first}-{first + n - 1})",
        "",
        f"Optimum (the best stationary policy, exactly): **{optimum.value:.4g}**{bound}. Within 5%: a return of "
        f"{target:.4g} or more. {n} seeds ({first}-{first + n - 1}), {steps[-1]:,} steps, exact returns at "
        f"{len(steps) - 1} checkpoints.",
        "",
        "| method | the tuned entry | final return: mean [min, max] | seeds within 5% at the end | steps to within 5%: "
        "median (seeds that got there) |",
        "|---|---|---|---|---|",
    ]
    for algo in algos:
        curve = curves[algo]
        final = curve[:, -1]
        reached = [steps_within(steps, values, target) for values in curve]
        got = [s for s in reached if s is not None]
        median = f"{int(np.median(got)):,} ({len(got)} of {n})" if got else f"not within {steps[-1]:,} (0 of {n})"
        settings = next(r["settings"] for r in runs if r["algo"] == algo)
        shown = ", ".join(
            f"{key} {value:.3g}" if isinstance(value, float) else f"{key} {value}" for key, value in settings.items()
        )
        lines.append(
            f"| `{ALGORITHMS[algo].__name__}` | {shown or 'the defaults'} | {final.mean():.4g} [{final.min():.4g}, "
            f"{final.max():.4g}] | {int((final >= target - 1e-12).sum())} of {n} | {median} |"
        )
    rng = np.random.default_rng(0)
    lines += ["", "| paired difference (same seeds) | final return | 95% interval | mean return over the checkpoints "
              "(the area under the curve) | 95% interval |", "|---|---|---|---|---|"]  # fmt: skip
    for algo in algos:
        if algo == "qlearning" or "qlearning" not in curves:
            continue
        final = curves[algo][:, -1] - curves["qlearning"][:, -1]
        area = curves[algo][:, 1:].mean(axis=1) - curves["qlearning"][:, 1:].mean(axis=1)
        (f_low, f_high), (a_low, a_high) = paired_interval(final, rng), paired_interval(area, rng)
        lines.append(
            f"| `{ALGORITHMS[algo].__name__}` - `QLearning` | {final.mean():+.4g} | [{f_low:+.4g}, {f_high:+.4g}] | "
            f"{area.mean():+.4g} | [{a_low:+.4g}, {a_high:+.4g}] |"
        )
    return "\n".join(lines), {"optimum": np.array(optimum.value), **curves}


def plot(results: dict[str, dict[str, np.ndarray]], steps: dict[str, list[int]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(results), figsize=(4.2 * len(results), 3.4), squeeze=False)
    for ax, (env_id, curves) in zip(axes[0], results.items(), strict=True):
        x = np.array(steps[env_id])
        for algo in ALGOS:
            if algo not in curves:
                continue
            curve = curves[algo]
            mean = curve.mean(axis=0)
            half = 1.96 * curve.std(axis=0, ddof=1) / np.sqrt(len(curve)) if len(curve) > 1 else 0 * mean
            ax.plot(x, mean, label=ALGORITHMS[algo].__name__)
            ax.fill_between(x, mean - half, mean + half, alpha=0.2)
        ax.axhline(float(curves["optimum"]), color="black", linestyle="--", linewidth=1, label="optimum")
        ax.set_title(env_id)
        ax.set_xlabel("env steps")
        ax.set_ylabel("exact greedy return")
    axes[0][0].legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def command_tail(args: argparse.Namespace) -> str:
    tail = f" --first-seed {args.first_seed}" if args.first_seed != FIRST_SEED else ""
    if args.envs != list(ENVS):
        tail += " --envs " + " ".join(args.envs)
    if args.algos != list(ALGOS):
        tail += " --algos " + " ".join(args.algos)
    return tail


def evaluate(args: argparse.Namespace) -> None:
    checkpoints = 2 if args.quick else args.checkpoints
    budgets = {env_id: 2_000 if args.quick else ENVS[env_id]["budget"] for env_id in args.envs}
    order = sorted(args.envs, key=lambda env_id: -ENVS[env_id]["budget"] * (10 if env_id == "Blackjack-v1" else 1))
    jobs = [(algo, env_id, args.first_seed + i, budgets[env_id], checkpoints, args.quick)
            for env_id in order for i in range(args.seeds) for algo in args.algos]  # fmt: skip
    start = time.perf_counter()
    runs = parallel_map(run_one, jobs, args.workers)
    wall = time.perf_counter() - start
    sections, results, steps = [], {}, {}
    for env_id in args.envs:
        env_runs = [r for r in runs if r["env"] == env_id]
        text, results[env_id] = env_report(env_id, env_runs, args.algos)
        steps[env_id] = env_runs[0]["steps"]
        sections.append(text)
    info = machine()
    header = (
        f"Written by `python scripts/toy_text.py evaluate --seeds {args.seeds}{command_tail(args)}`, commit {git_commit()}, "
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {info['cpu']} ({info['usable_cores']} usable cores); "
        f"{len(jobs)} runs in {wall / 60:.1f} min, {args.workers} at a time."
    )
    figure = FIGURE if args.first_seed == FIRST_SEED else FIGURE.with_name(f"{FIGURE.stem}_{args.first_seed}.png")
    body = header + "\n\n" + "\n\n".join(sections) + f"\n\n![Exact greedy return along learning](img/{figure.name})"
    print(body)
    if args.quick:
        return
    plot(results, steps, figure)
    update_section(PAGE, "evaluation" if args.first_seed == FIRST_SEED else f"evaluation-{args.first_seed}", body, TITLE)
    print(f"wrote {PAGE} and {figure}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("stage", nargs="?", choices=("tune", "evaluate"), help="(both with --quick)")
    parser.add_argument("--algos", nargs="+", default=list(ALGOS), choices=ALGOS)
    parser.add_argument("--envs", nargs="+", default=list(ENVS), choices=list(ENVS))
    parser.add_argument("--n-trials", type=int, default=20, help="trials per study (the same for every method)")
    parser.add_argument("--n-startup-trials", type=int, default=8)
    parser.add_argument("--n-evaluations", type=int, default=4)
    parser.add_argument("--seeds", type=int, default=20, help="held-out seeds per entry (from --first-seed)")
    parser.add_argument("--first-seed", type=int, default=FIRST_SEED, help="the first held-out seed (default 2000)")
    parser.add_argument("-p", "--params", nargs="*", default=[], metavar="KEY=VALUE",
                        help="tune: settings every trial of every study gets (its studies kept apart)")  # fmt: skip
    parser.add_argument("--checkpoints", type=int, default=10)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--quick", action="store_true", help="2 trials, then 2 seeds with the defaults, 2,000 steps")
    args = parser.parse_args()
    args.fixed = parse_overrides(args.params)
    if args.quick:
        args.n_trials, args.n_startup_trials, args.seeds = 2, 1, 2
        args.envs = [env_id for env_id in args.envs if env_id in ("FrozenLake-v1", "CliffWalking-v1")]
        tune(args)
        evaluate(args)
        return
    if args.stage is None:
        parser.error("give a stage: tune or evaluate (or --quick)")
    tune(args) if args.stage == "tune" else evaluate(args)


if __name__ == "__main__":
    main()
