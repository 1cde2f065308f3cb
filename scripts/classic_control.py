"""The five algorithms on gymnasium's classic control, variant by variant, at SB3 DQN's budgets.

Each *variant* is a named set of constructor settings per algorithm (the library defaults, the defaults before a
change, one extension switched on, ...). Every (variant, algorithm, env) learns from ``--seeds`` seeds for the
env's budget (the steps at which rl-zoo3's tuned SB3 DQN reaches its score: MountainCar-v0 -100.8 at 120k steps,
Acrobot-v1 -76.6 at 100k, CartPole-v1 500 at 50k), then is evaluated greedily for ``--eval-episodes`` episodes on
an env seeded apart from training. The table gives the mean evaluation return over seeds with a 95% t-interval, the
wall time and the steps/s of learning.

    python scripts/classic_control.py --variants defaults paper-defaults --seeds 5   # writes docs/classic-control.md
    python scripts/classic_control.py --list                                         # the variants
    python scripts/classic_control.py --quick                                        # smoke run, prints only
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

from sb3_ertsq.experiment import ALGORITHMS
from sb3_ertsq.experiment.protocol import parallel_map
from sb3_ertsq.experiment.provenance import git_commit, machine
from sb3_ertsq.experiment.report import update_section

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUTPUT = ROOT / "docs" / "classic-control.md"

# The grid of discrete(·) per env: CartPole's velocities are unbounded, so the grid needs bounds there
# (cart ±3 and pole ±3.5 rad/s hold all but the rarest states of the episodes these agents run).
ENVS: dict[str, dict[str, Any]] = {
    "MountainCar-v0": {"budget": 120_000, "dqn": -100.8, "grid": {}},
    "Acrobot-v1": {"budget": 100_000, "dqn": -76.6, "grid": {}},
    "CartPole-v1": {"budget": 50_000, "dqn": 500.0, "grid": {"bounds": ([-2.4, -3.0, -0.21, -3.5], [2.4, 3.0, 0.21, 3.5])}},
}
ALGOS = ("qlearning", "erqlearning", "dynaq", "treedynaq", "ertsq")
TREE = ("treedynaq", "ertsq")

# The constructors' defaults before issue 14 unified them (QLearning, ERQLearning, DynaQ: β 0.1, γ 0.99, ε 0.1;
# the tree methods: Table I's β 0.7, γ 0.8, ε 0.05, T 5, σ²_sth in grid cells, no condition 4).
_OLD_TABLE = {"learning_rate": 0.1, "gamma": 0.99, "exploration_rate": 0.1}
_OLD_TREE = {
    "learning_rate": 0.7,
    "gamma": 0.8,
    "exploration_rate": 0.05,
    "state_variance_threshold": 0.032411465,
    "state_variance_units": "cells",
    "terminal_variance_threshold": None,
}


def _all(settings: dict[str, Any], tree: dict[str, Any] | None = None) -> dict[str, dict[str, Any]]:
    return {algo: {**settings, **((tree or {}) if algo in TREE else {})} for algo in ALGOS}


VARIANTS: dict[str, dict[str, dict[str, Any]]] = {
    "defaults": _all({}),
    "old-defaults": {algo: dict(_OLD_TREE if algo in TREE else _OLD_TABLE) for algo in ALGOS},
    "no-terminal-split": {algo: {"terminal_variance_threshold": None} for algo in TREE},
    "cells-units": {algo: {"state_variance_units": "cells", "state_variance_threshold": 0.032411465} for algo in TREE},
    "dqn-exploration": _all({"exploration_fraction": 0.1, "exploration_final_eps": 0.05}),
    "relative-delta-q": {"ertsq": {"delta_q_scale": "relative"}},
    "planning-0": {algo: {"planning_steps": 0} for algo in ("erqlearning", "dynaq", *TREE)},
    "planning-2": {algo: {"planning_steps": 2} for algo in ("erqlearning", "dynaq", *TREE)},
    "max-leaves-16k": {algo: {"max_leaves": 16_384} for algo in TREE},
    "bins-6": _all({"bins": 6}),
    "bins-6-planning-0": {algo: {"bins": 6, "planning_steps": 0} for algo in TREE},
}


def run_one(job: tuple[str, str, str, int, int, int]) -> dict[str, Any]:
    """Learn one (variant, algo, env, seed) for ``budget`` steps and evaluate it greedily."""
    variant, algo, env_id, seed, budget, eval_episodes = job
    settings = {**ENVS[env_id]["grid"], **VARIANTS[variant].get(algo, {})}
    model = ALGORITHMS[algo](env_id, seed=seed, **settings)
    start = time.perf_counter()
    with model:
        model.learn(budget)
        seconds = time.perf_counter() - start
        eval_env = Monitor(gym.make(env_id))
        eval_env.reset(seed=1_000_000 + seed)
        returns, _ = evaluate_policy(
            model, eval_env, n_eval_episodes=eval_episodes, deterministic=True, return_episode_rewards=True
        )
        eval_env.close()
        leaves = model.tree_model.n_leaves if hasattr(model, "tree_model") else None
    return {
        "variant": variant,
        "algo": algo,
        "env": env_id,
        "seed": seed,
        "budget": budget,
        "return": float(np.mean(returns)),
        "seconds": seconds,
        "steps_per_s": budget / seconds,
        "leaves": leaves,
    }


def t_interval(values: list[float]) -> tuple[float, float, float]:
    """Mean and 95% Student-t interval (the critical values for up to 30 samples, else 1.96)."""
    mean = statistics.fmean(values)
    if len(values) < 2:
        return mean, mean, mean
    critical = {2: 12.71, 3: 4.30, 4: 3.18, 5: 2.78, 6: 2.57, 7: 2.45, 8: 2.36, 9: 2.31, 10: 2.26}.get(len(values), 2.0)
    half = critical * statistics.stdev(values) / math.sqrt(len(values))
    return mean, mean - half, mean + half


def _describe(info: dict[str, str | int | None]) -> str:
    return f"{info['cpu']} ({info['usable_cores']} usable cores), Python {info['python']}"


def table(results: list[dict[str, Any]], variants: list[str]) -> str:
    lines = []
    for env_id in ENVS:
        rows = [r for r in results if r["env"] == env_id]
        if not rows:
            continue
        spec = ENVS[env_id]
        lines += [
            f"### {env_id} ({spec['budget']:,} steps; SB3 DQN with rl-zoo3's settings: {spec['dqn']:g})",
            "",
            "| algorithm | " + " | ".join(variants) + " |",
            "|---|" + "---|" * len(variants),
        ]
        for algo in ALGOS:
            cells = []
            for variant in variants:
                mine = [r for r in rows if r["algo"] == algo and r["variant"] == variant]
                if not mine:
                    cells.append("—")
                    continue
                mean, low, high = t_interval([r["return"] for r in mine])
                speed = statistics.median(r["steps_per_s"] for r in mine)
                cells.append(f"**{mean:.1f}** [{low:.1f}, {high:.1f}] · {speed / 1000:.0f}k/s")
            lines.append(f"| `{ALGORITHMS[algo].__name__}` | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--variants", nargs="+", default=["defaults", "old-defaults"], choices=sorted(VARIANTS))
    parser.add_argument("--algos", nargs="+", default=list(ALGOS), choices=ALGOS)
    parser.add_argument("--envs", nargs="+", default=list(ENVS), choices=list(ENVS))
    parser.add_argument("--seeds", type=int, default=5, help="training seeds 0..n-1 per cell")
    parser.add_argument("--budget-scale", type=float, default=1.0, help="multiple of DQN's budget (2, 5: the issue's)")
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--key", default=None, help="the section of the page to write (default: from the variants)")
    parser.add_argument("--output", type=Path, default=DEFAULT_OUTPUT)
    parser.add_argument("--list", action="store_true", help="list the variants and exit")
    parser.add_argument("--quick", action="store_true", help="one seed, 2,000 steps, QLearning and ERTSQ; prints only")
    args = parser.parse_args()
    if args.list:
        for name, settings in VARIANTS.items():
            print(f"{name}: {json.dumps(settings)}")
        return
    if args.quick:
        args.seeds, args.algos, args.eval_episodes, args.output = 1, ["qlearning", "ertsq"], 1, None
    jobs = [
        (
            variant,
            algo,
            env_id,
            seed,
            2_000 if args.quick else int(ENVS[env_id]["budget"] * args.budget_scale),
            args.eval_episodes,
        )
        for env_id in args.envs
        for algo in args.algos
        for variant in args.variants
        if algo in VARIANTS[variant]
        for seed in range(args.seeds)
    ]
    start = time.perf_counter()
    results = parallel_map(run_one, jobs, args.workers)
    wall = time.perf_counter() - start
    body = table(results, args.variants)
    print(body)
    if args.output is None:
        return
    command = "python scripts/classic_control.py " + " ".join(
        [f"--variants {' '.join(args.variants)}", f"--seeds {args.seeds}"]
        + ([f"--budget-scale {args.budget_scale:g}"] if args.budget_scale != 1.0 else [])
        + ([f"--algos {' '.join(args.algos)}"] if list(args.algos) != list(ALGOS) else [])
        + ([f"--envs {' '.join(args.envs)}"] if list(args.envs) != list(ENVS) else [])
    )
    key = args.key or "-".join(args.variants) + (f"-x{args.budget_scale:g}" if args.budget_scale != 1.0 else "")
    header = (
        f"## {', '.join(args.variants)}{f' at {args.budget_scale:g}x the budgets' if args.budget_scale != 1.0 else ''}\n\n"
        f"Written by `{command}`, commit {git_commit()}, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
        f"{_describe(machine())}; {len(jobs)} runs in {wall / 60:.1f} min with {args.workers} workers. Each cell: the "
        f"mean greedy evaluation return over seeds 0-{args.seeds - 1} ({args.eval_episodes} episodes each on an env "
        "seeded apart from training) [95% t-interval] · median learning steps/s."
    )
    update_section(args.output, key, header + "\n\n" + body, "Classic control: gymnasium's MountainCar, Acrobot, CartPole")
    raw = args.output.with_suffix(".json")
    previous = json.loads(raw.read_text()) if raw.exists() else {}
    previous[key] = results
    raw.write_text(json.dumps(previous, indent=1))


if __name__ == "__main__":
    main()
