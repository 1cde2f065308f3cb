"""Tune every algorithm on gymnasium's classic control with ``sb3-ertsq sweep``, the same trial budget each.

For each env (MountainCar-v0, Acrobot-v1, CartPole-v1) and algorithm, one study of ``--n-trials`` trials: TPE
(``--n-startup-trials`` random ones first), the median pruner, study seed ``--seed`` (trial k learns from seed
``seed * 1_000_003 + k``, so seeds 0..n-1 for study seed 0), each trial learning for SB3 DQN's budget on the env
(experiments/classic-control.yml) and scored by the mean greedy return of ``--n-eval-episodes`` episodes. The grid of
discrete(·) is searched too (``--search bins=[...]``, per env: a 6-D grid of 20 bins would not fit in memory);
CartPole-v1's grid bounds are fixed (docs/classic-control.md says why). The best trial of each study becomes the
env's entry of ``sb3_ertsq/hyperparams/<algo>.yml`` (between ``# begin: tuned <env>`` and ``# end: tuned <env>``),
and the page gets a table of the studies.

    python scripts/tune_classic_control.py                 # 15 studies of 30 trials, 2 at a time (~1 hour on 2 cores)
    python scripts/tune_classic_control.py --quick         # 2 trials of 2,000 steps, QLearning and ERTSQ, one env
    sb3-ertsq experiment run experiments/classic-control.yml --out DIR   # then evaluate them on seeds no trial used

The studies are journal files under ``runs/tuning/``: rerunning the command resumes them (each stops at
``--n-trials`` finished trials).
"""

from __future__ import annotations

import argparse
import csv
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

from sb3_ertsq.experiment import ALGORITHMS
from sb3_ertsq.experiment.protocol import parallel_map
from sb3_ertsq.experiment.provenance import git_commit, machine
from sb3_ertsq.experiment.report import update_section
from sb3_ertsq.experiment.sweep import SweepSettings, run_sweep, trial_seed

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUTPUT = ROOT / "docs" / "classic-control.md"
# Each env's step budget (where rl-zoo3's tuned SB3 DQN reaches its score) and the grid's fixed settings: CartPole's
# velocities are unbounded, so its grid spans the termination bounds and velocities of +-3 / +-3.5 (the bounds of
# experiments/classic-control.yml, where the tuned entries are evaluated on seeds no trial used).
ENVS: dict[str, dict[str, Any]] = {
    "MountainCar-v0": {"budget": 120_000, "grid": {}},
    "Acrobot-v1": {"budget": 100_000, "grid": {}},
    "CartPole-v1": {"budget": 50_000, "grid": {"bounds": ([-2.4, -3.0, -0.21, -3.5], [2.4, 3.0, 0.21, 3.5])}},
}
ALGOS = ("qlearning", "erqlearning", "dynaq", "treedynaq", "ertsq")

ROOT = Path(__file__).resolve().parents[1]
HYPERPARAMS = ROOT / "sb3_ertsq" / "hyperparams"
# bins per dimension searched: the car's 2-D grid can be fine; a 6-D grid of b bins holds b**6 cells (Acrobot)
BINS: dict[str, list[int]] = {
    "MountainCar-v0": [10, 20, 30, 40],
    "Acrobot-v1": [4, 6, 8, 10],
    "CartPole-v1": [4, 6, 8, 10, 14],
}


def study_settings(algo: str, env_id: str, args: argparse.Namespace, root: Path) -> SweepSettings:
    return SweepSettings(
        algo=algo,
        env=env_id,
        n_trials=args.n_trials,
        max_total_trials=args.n_trials,  # a rerun finishes the study instead of adding to it
        n_timesteps=2_000 if args.quick else ENVS[env_id]["budget"],
        n_evaluations=args.n_evaluations,
        n_eval_episodes=args.n_eval_episodes,
        n_startup_trials=args.n_startup_trials,
        seed=args.seed,
        output_dir=str(root / env_id / algo),
        fixed=dict(ENVS[env_id]["grid"]) or None,
        search={"bins": BINS[env_id]},
    )


def run_study(settings: SweepSettings) -> dict[str, Any]:
    """One study; returns its summary (the best trial, the counts by state, the wall time)."""
    start = time.perf_counter()
    study = run_sweep(settings, log=lambda message: None)
    seconds = time.perf_counter() - start
    states = [trial.state.name for trial in study.get_trials(deepcopy=False)]
    best = study.best_trial
    return {
        "algo": settings.algo,
        "env": settings.env,
        "trials": len(states),
        "complete": states.count("COMPLETE"),
        "pruned": states.count("PRUNED"),
        "fail": states.count("FAIL"),
        "best_number": best.number,
        "best_value": best.value,
        "best_seed": best.user_attrs.get("seed"),
        "best_params": best.params,
        "seconds": seconds,
        "output_dir": settings.output_dir,
        "median_complete": statistics.median(
            trial.value for trial in study.get_trials(deepcopy=False) if trial.state.name == "COMPLETE"
        ),
    }


def run_studies(jobs: list[SweepSettings], workers: int, value_format: str = ".1f") -> list[dict[str, Any]]:
    """:func:`run_study` for every job, ``workers`` at a time, printing a line per study as it ends."""

    def progress(index: int, summary: dict[str, Any]) -> None:
        print(
            f"  {summary['env']} {summary['algo']}: best {summary['best_value']:{value_format}} (trial "
            f"{summary['best_number']}), {summary['complete']}/{summary['pruned']}/{summary['fail']}, "
            f"{summary['seconds'] / 60:.1f} min",
            flush=True,
        )

    return parallel_map(run_study, jobs, workers, on_result=progress)


def put_entry(path: Path, env_id: str, block: str) -> None:
    """Write ``block`` as the tuned entry of ``env_id`` in ``path``, replacing the previous one (kept by markers)."""
    begin, end = f"# begin: tuned {env_id}", f"# end: tuned {env_id}"
    text = path.read_text() if path.exists() else ""
    section = f"{begin}\n{block.rstrip()}\n{end}\n"
    if begin in text and end in text:
        before, rest = text.split(begin, 1)
        after = rest.split(end, 1)[1].lstrip("\n")
        text = before + section + ("\n" + after if after else "")
    else:
        text = text.rstrip("\n") + "\n\n" + section
    path.write_text(text)
    content = yaml.safe_load(text)  # the file must stay one valid mapping with the entry in it
    assert isinstance(content, dict) and env_id in content, f"{path}: the tuned entry of {env_id} did not land"


def entry_block(summary: dict[str, Any], args: argparse.Namespace) -> str:
    """The best trial's entry (as ``sb3-ertsq sweep`` writes it) under a comment saying where it comes from."""
    written = (Path(summary["output_dir"]) / f"{summary['algo']}.yml").read_text()
    body = "\n".join(line for line in written.splitlines() if not line.startswith("#"))
    first, last = trial_seed(args.seed, 0), trial_seed(args.seed, args.n_trials - 1)
    return (
        f"# Tuned by scripts/tune_classic_control.py (commit {git_commit()}): {summary['trials']} trials of sb3-ertsq sweep\n"
        f"# (TPE after {args.n_startup_trials} random, median pruner, trial seeds {first}-{last}), "
        f"{ENVS[summary['env']]['budget']:,} steps each;\n"
        f"# best: trial {summary['best_number']} (seed {summary['best_seed']}), mean greedy return "
        f"{summary['best_value']:.1f} over {args.n_eval_episodes} episodes. Evaluated on other seeds in "
        "docs/classic-control.md.\n" + body
    )


def table(summaries: list[dict[str, Any]]) -> str:
    lines = []
    for env_id in ENVS:
        rows = [s for s in summaries if s["env"] == env_id]
        if not rows:
            continue
        lines += [
            f"### {env_id} ({ENVS[env_id]['budget']:,} steps per trial; bins searched: {BINS[env_id]})",
            "",
            "| algorithm | best trial's return (its seed) | median of completed trials | complete / pruned / failed"
            " | study wall time | best bins, β, γ, ε, T |",
            "|---|---|---|---|---|---|",
        ]
        for algo in ALGOS:
            for s in (s for s in rows if s["algo"] == algo):
                params = s["best_params"]
                chosen = ", ".join(
                    f"{params[name]:.3g}" if isinstance(params.get(name), float) else str(params.get(name, "—"))
                    for name in ("bins", "learning_rate", "gamma", "exploration_rate", "planning_steps")
                )
                lines.append(
                    f"| `{ALGORITHMS[algo].__name__}` | {s['best_value']:.1f} (trial {s['best_number']}, seed "
                    f"{s['best_seed']}) | {s['median_complete']:.1f} | {s['complete']} / {s['pruned']} / {s['fail']} | "
                    f"{s['seconds'] / 60:.1f} min | {chosen} |"
                )
        lines.append("")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algos", nargs="+", default=list(ALGOS), choices=ALGOS)
    parser.add_argument("--envs", nargs="+", default=list(ENVS), choices=list(ENVS))
    parser.add_argument("--n-trials", type=int, default=30, help="trials per study (the same for every algorithm)")
    parser.add_argument("--n-startup-trials", type=int, default=10)
    parser.add_argument("--n-evaluations", type=int, default=5)
    parser.add_argument("--n-eval-episodes", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0, help="the study seed (trial seeds 0..n-1 for 0)")
    parser.add_argument("--workers", type=int, default=2, help="studies run at once")
    parser.add_argument("--quick", action="store_true", help="2 trials of 2,000 steps, QLearning and ERTSQ, CartPole")
    args = parser.parse_args()
    if args.quick:
        args.n_trials, args.n_startup_trials, args.algos, args.envs = 2, 1, ["qlearning", "ertsq"], ["CartPole-v1"]
    root = Path(tempfile.mkdtemp(prefix="tune-")) if args.quick else ROOT / "runs" / "tuning"
    # the slowest env first, so that the workers end together
    order = sorted(args.envs, key=lambda env_id: -ENVS[env_id]["budget"] * (2 if env_id == "Acrobot-v1" else 1))
    jobs = [study_settings(algo, env_id, args, root) for env_id in order for algo in reversed(args.algos)]
    start = time.perf_counter()

    summaries = run_studies(jobs, args.workers)
    wall = time.perf_counter() - start
    body = table(summaries)
    print(body)
    with open(root / "summary.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=[key for key in summaries[0] if key != "best_params"])
        writer.writeheader()
        writer.writerows({key: value for key, value in s.items() if key != "best_params"} for s in summaries)
    if args.quick:
        for s in summaries:
            print(entry_block(s, args))
        return
    for s in summaries:
        put_entry(HYPERPARAMS / f"{s['algo']}.yml", s["env"], entry_block(s, args))
    info = machine()
    header = (
        "## Tuning (issue 11)\n\n"
        f"Written by `python scripts/tune_classic_control.py --n-trials {args.n_trials}`, commit {git_commit()}, "
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {info['cpu']} ({info['usable_cores']} usable cores); "
        f"{len(jobs)} studies in {wall / 60:.1f} min, {args.workers} at a time. Each study: {args.n_trials} trials "
        f"of `sb3-ertsq sweep` (TPE after {args.n_startup_trials} random trials, median pruner over "
        f"{args.n_evaluations} evaluations), scored by the mean greedy return of {args.n_eval_episodes} episodes at "
        "the end of the trial's budget. The best entries are in `sb3_ertsq/hyperparams/<algo>.yml`; a best trial's "
        "return is the maximum of 30 noisy draws, so it overstates what the entry does on fresh seeds (next section)."
    )
    update_section(
        DEFAULT_OUTPUT, "tuning", header + "\n\n" + body, "Classic control: gymnasium's MountainCar, Acrobot, CartPole"
    )


if __name__ == "__main__":
    main()
