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
    python scripts/tune_classic_control.py --representation tile_coding   # Q by tile coding (docs/classic-control.md)

With ``--representation tile_coding`` Q is tile-coded (``policy_kwargs``) for the algorithms that learn with it
(QLearning, ERQLearning, TreeDynaQ, ERTSQ), the tilings and tiles are searched in place of the bins (:data:`TILE_SEARCH`, the
grid fixed at :data:`TILE_CODING_BINS` for what it still indexes: ΔQ and the plan counts), and so is the
initial value of Q (optimism: the book's MountainCar explores with Q = 0 under rewards of -1, ε = 0); the best
entries go to ``sb3_ertsq/hyperparams/tile_coding/<algo>.yml``.
    sb3-ertsq experiment run experiments/classic-control.yml --out DIR   # then evaluate them on seeds no trial used

The studies are journal files under ``runs/tuning/``: rerunning the command resumes them (each stops at
``--n-trials`` finished trials).
"""

from __future__ import annotations

import argparse
import csv
import re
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
from sb3_ertsq.experiment.sweep import SweepSettings, run_sweep, trial_seed, trial_seeds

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
# the algorithms that learn with tile coding (DynaQ's table holds cells)
TILE_ALGOS = ("qlearning", "erqlearning", "treedynaq", "ertsq")
TILINGS = "policy_kwargs.representation_kwargs.tilings"
TILES = "policy_kwargs.representation_kwargs.tiles"
# tile coding's search per env: k tilings, intervals per dimension of one tiling, Q's initial value (0 is optimistic
# under MountainCar's and Acrobot's rewards of -1; CartPole's +1 per step needs a positive one to be)
TILE_SEARCH: dict[str, dict[str, list[Any]]] = {
    "MountainCar-v0": {TILINGS: [4, 8, 16], TILES: [4, 6, 8, 10, 12], "initial_q_value": [0.0, 10.0]},
    # Acrobot also searches Watkins's λ and γ up to 1: the book's tile-coded Acrobot learns undiscounted with traces
    # (Sutton & Barto 1998, section 11.3: 48 tilings, γ = 1, λ = 0.9, ε = 0; Sutton 1996), and Q(0.8) was
    # Acrobot's clear win in experiments/classic-control-tiles.yml
    "Acrobot-v1": {
        TILINGS: [4, 8, 16],
        TILES: [3, 4, 5, 6],
        "initial_q_value": [0.0, 10.0],
        "gamma": [0.95, 0.99, 0.995, 1.0],
        "trace_decay": [0.0, 0.5, 0.8, 0.9, 0.95],
    },
    "CartPole-v1": {TILINGS: [4, 8, 16], TILES: [3, 4, 6, 8], "initial_q_value": [0.0, 20.0, 100.0]},
}
# the grid under tile coding (it indexes ΔQ and the plan counts per cell, which the tuned entries do not use)
TILE_CODING_BINS = {"MountainCar-v0": 10, "Acrobot-v1": 4, "CartPole-v1": 6}

ROOT = Path(__file__).resolve().parents[1]
HYPERPARAMS = ROOT / "sb3_ertsq" / "hyperparams"
# bins per dimension searched: the car's 2-D grid can be fine; a 6-D grid of b bins holds b**6 cells (Acrobot)
BINS: dict[str, list[int]] = {
    "MountainCar-v0": [10, 20, 30, 40],
    "Acrobot-v1": [4, 6, 8, 10],
    "CartPole-v1": [4, 6, 8, 10, 14],
}


def study_settings(algo: str, env_id: str, args: argparse.Namespace, root: Path) -> SweepSettings:
    fixed, search = dict(ENVS[env_id]["grid"]), {"bins": BINS[env_id]}
    if args.representation == "tile_coding":
        fixed.update(bins=TILE_CODING_BINS[env_id], policy_kwargs={"representation": "tile_coding"})
        search = TILE_SEARCH[env_id]
    return SweepSettings(
        algo=algo,
        env=env_id,
        n_trials=args.n_trials,
        max_total_trials=args.n_trials,  # a rerun finishes the study instead of adding to it
        n_timesteps=2_000 if args.quick else ENVS[env_id]["budget"],
        n_evaluations=args.n_evaluations,
        n_eval_episodes=args.n_eval_episodes,
        seeds_per_trial=args.seeds_per_trial,
        n_startup_trials=args.n_startup_trials,
        seed=args.seed,
        output_dir=str(root / env_id / algo),
        fixed=fixed or None,
        search=search,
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


# the tuned entry's comment line that records its best trial's return (entry_block)
SCORE_LINE = re.compile(r"^# best: trial \d+ \(seed \d+\), mean greedy return (-?[\d.]+) over", re.MULTILINE)


def entry_score(path: Path, env_id: str) -> float | None:
    """The best trial's return recorded in the tuned entry of ``env_id`` in ``path``; None when there is none."""
    begin, end = f"# begin: tuned {env_id}", f"# end: tuned {env_id}"
    text = path.read_text() if path.exists() else ""
    if begin not in text or end not in text:
        return None
    found = SCORE_LINE.search(text.split(begin, 1)[1].split(end, 1)[0])
    return float(found.group(1)) if found else None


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


def entry_block(summary: dict[str, Any], args: argparse.Namespace, commit: str) -> str:
    """The best trial's entry (as ``sb3-ertsq sweep`` writes it) under a comment saying where it comes from."""
    written = (Path(summary["output_dir"]) / f"{summary['algo']}.yml").read_text()
    body = "\n".join(line for line in written.splitlines() if not line.startswith("#"))
    first, last = trial_seed(args.seed, 0), trial_seeds(args.seed, args.n_trials - 1, args.seeds_per_trial)[-1]
    return (
        f"# Tuned by scripts/tune_classic_control.py (commit {commit}): {summary['trials']} trials of sb3-ertsq sweep\n"
        f"# (TPE after {args.n_startup_trials} random, median pruner, trial seeds {first}-{last}), "
        f"{ENVS[summary['env']]['budget']:,} steps each;\n"
        f"# best: trial {summary['best_number']} (seed {summary['best_seed']}), mean greedy return "
        f"{summary['best_value']:.1f} over {args.n_eval_episodes} episodes"
        + (f" (the mean of its {args.seeds_per_trial} seeds)" if args.seeds_per_trial > 1 else "")
        + ". Evaluated on other seeds in "
        "docs/classic-control.md.\n" + body
    )


def searched(env_id: str, tiles: bool) -> str:
    if not tiles:
        return f"bins {BINS[env_id]}"
    return ", ".join(f"{name.rsplit('.', 1)[-1]} {choices}" for name, choices in TILE_SEARCH[env_id].items())


def table(summaries: list[dict[str, Any]], tiles: bool = False, kept: dict[tuple[str, str], float] | None = None) -> str:
    """The studies' table per env; ``kept``: (env, algo) whose earlier entry scored better and stays."""
    kept = kept or {}
    names: tuple[str, ...] = (TILINGS, TILES, "initial_q_value") if tiles else ("bins",)
    names += ("learning_rate", "gamma", "exploration_rate", "planning_steps")
    heading = "tilings, tiles, Q₀" if tiles else "bins"
    heading += ", β, γ, ε, T" + (", λ" if tiles else "")
    if tiles:
        names += ("trace_decay",)
    lines = []
    for env_id in ENVS:
        rows = [s for s in summaries if s["env"] == env_id]
        if not rows:
            continue
        lines += [
            f"### {env_id} ({ENVS[env_id]['budget']:,} steps per trial; searched: {searched(env_id, tiles)})",
            "",
            "| algorithm | best trial's return (its seed) | median of completed trials | complete / pruned / failed"
            f" | study wall time | best {heading} |",
            "|---|---|---|---|---|---|",
        ]
        for algo in ALGOS:
            for s in (s for s in rows if s["algo"] == algo):
                params = s["best_params"]
                chosen = ", ".join(
                    f"{params[name]:.3g}" if isinstance(params.get(name), float) else str(params.get(name, "—"))
                    for name in names
                )
                lines.append(
                    f"| `{ALGORITHMS[algo].__name__}` | {s['best_value']:.1f} (trial {s['best_number']}, seed "
                    f"{s['best_seed']}) | {s['median_complete']:.1f} | {s['complete']} / {s['pruned']} / {s['fail']} | "
                    f"{s['seconds'] / 60:.1f} min | {chosen} |"
                )
        for (env, algo), score in kept.items():
            if env == env_id:
                lines += [
                    "",
                    f"`{ALGORITHMS[algo].__name__}` keeps its earlier entry (best trial {score:.1f} on the same trial seeds).",
                ]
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
    parser.add_argument("--representation", choices=("grid", "tile_coding"), default="grid", help="how Q is represented")
    parser.add_argument(
        "--seeds-per-trial", type=int, default=1, help="seeds each trial learns from (the committed entries: 1)"
    )
    parser.add_argument("--overwrite", action="store_true", help="write every study's best, even over a better entry")
    args = parser.parse_args()
    tiles = args.representation == "tile_coding"
    if tiles:
        args.algos = [algo for algo in args.algos if algo in TILE_ALGOS]
    if args.quick:
        args.n_trials, args.n_startup_trials, args.algos, args.envs = 2, 1, ["qlearning", "ertsq"], ["CartPole-v1"]
    root = Path(tempfile.mkdtemp(prefix="tune-")) if args.quick else ROOT / "runs" / ("tuning-tiles" if tiles else "tuning")
    # the slowest env first, so that the workers end together
    order = sorted(args.envs, key=lambda env_id: -ENVS[env_id]["budget"] * (2 if env_id == "Acrobot-v1" else 1))
    jobs = [study_settings(algo, env_id, args, root) for env_id in order for algo in reversed(args.algos)]
    start = time.perf_counter()

    commit = git_commit()  # before the entries below change the tree
    summaries = run_studies(jobs, args.workers)
    wall = time.perf_counter() - start
    print(table(summaries, tiles))
    with open(root / "summary.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=[key for key in summaries[0] if key != "best_params"])
        writer.writeheader()
        writer.writerows({key: value for key, value in s.items() if key != "best_params"} for s in summaries)
    if args.quick:
        for s in summaries:
            print(entry_block(s, args, commit))
        return
    folder = HYPERPARAMS / "tile_coding" if tiles else HYPERPARAMS
    folder.mkdir(exist_ok=True)
    kept: dict[tuple[str, str], float] = {}
    for s in summaries:
        path = folder / f"{s['algo']}.yml"
        earlier = entry_score(path, s["env"])
        # studies on the same trial seeds compete: an earlier entry whose best trial did better stays
        if earlier is not None and earlier > s["best_value"] and not args.overwrite:
            kept[(s["env"], s["algo"])] = earlier
            print(f"  {s['env']} {s['algo']}: the earlier entry ({earlier:.1f}) stays", flush=True)
            continue
        put_entry(path, s["env"], entry_block(s, args, commit))
    write_tuning_section(summaries, args, tiles, kept, commit, folder, wall, len(jobs))


def write_tuning_section(
    summaries: list[dict[str, Any]],
    args: argparse.Namespace,
    tiles: bool,
    kept: dict[tuple[str, str], float],
    commit: str,
    folder: Path,
    wall: float,
    n_jobs: int,
) -> None:
    """The page's tuning section: this run's tables, and those of the envs it did not tune from the run before."""
    section = "tuning-tile-coding" if tiles else "tuning"
    begin, end = f"<!-- begin: {section} -->", f"<!-- end: {section} -->"
    text = DEFAULT_OUTPUT.read_text() if DEFAULT_OUTPUT.exists() else ""
    earlier = text.split(begin, 1)[1].split(end, 1)[0] if begin in text and end in text else ""
    others = [
        "### " + part.strip()
        for part in earlier.split("\n### ")[1:]
        if part.split(" ", 1)[0] in ENVS and part.split(" ", 1)[0] not in args.envs
    ]
    before = re.search(r"commit (\w+)", earlier)
    info = machine()
    title = "## Tuning with tile coding\n\n" if tiles else "## Tuning (issue 11)\n\n"
    command = "python scripts/tune_classic_control.py" + (" --representation tile_coding" if tiles else "")
    if set(args.envs) != set(ENVS):
        command += " --envs " + " ".join(args.envs)
    header = title + (
        f"Written by `{command} --n-trials {args.n_trials}`, commit {commit}, "
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {info['cpu']} ({info['usable_cores']} usable cores); "
        f"{n_jobs} studies in {wall / 60:.1f} min, {args.workers} at a time. Each study: {args.n_trials} trials "
        f"of `sb3-ertsq sweep` (TPE after {args.n_startup_trials} random trials, median pruner over "
        f"{args.n_evaluations} evaluations), scored by the mean greedy return of {args.n_eval_episodes} episodes at "
        f"the end of the trial's budget. The best entries are in `{folder.relative_to(ROOT)}/<algo>.yml`; an earlier "
        "entry whose best trial did better (on the same trial seeds) stays unless `--overwrite`. A best trial's "
        "return is the maximum of 30 noisy draws, so it overstates what the entry does on fresh seeds (next section)."
    )
    if others:
        header += (
            f" The tables of {', '.join(part.split(' ', 2)[1] for part in others)} are from the run before"
            f"{f' (commit {before.group(1)})' if before else ''}."
        )
    body = "\n\n".join([table(summaries, tiles, kept).rstrip(), *others])
    update_section(
        DEFAULT_OUTPUT, section, header + "\n\n" + body, "Classic control: gymnasium's MountainCar, Acrobot, CartPole"
    )


if __name__ == "__main__":
    main()
