"""The five algorithms on gymnasium's classic control, variant by variant, at SB3 DQN's budgets and multiples of them.

Each *variant* is a named set of constructor settings per algorithm (the library defaults, the defaults before a
change, one extension switched on, the tuned entries of ``sb3_ertsq/hyperparams/*.yml``, ...). Every (variant,
algorithm, env) learns from ``--seeds`` seeds up to each checkpoint (multiples of the env's budget: the steps at
which rl-zoo3's tuned SB3 DQN reaches its score, MountainCar-v0 -100.8 at 120k steps, Acrobot-v1 -76.6 at 100k,
CartPole-v1 500 at 50k) and is evaluated greedily there for ``--eval-episodes`` episodes on an env seeded apart from
training. A run reaches its checkpoints by successive ``learn(..., reset_num_timesteps=False)`` calls, which learn
exactly what one ``learn()`` of the same total does (tests/test_contract.py), so the 1x figure of a 1-2-5x run is
the figure of a 1x run. ``dqn`` is SB3's DQN with rl-zoo3's tuned settings, run by the same code.

    python scripts/classic_control.py --variants defaults old-defaults --seeds 5   # writes docs/classic-control.md
    python scripts/classic_control.py --variants tuned --algos qlearning ertsq dqn --checkpoints 1 2 5 --first-seed 1000
    python scripts/classic_control.py --list                                       # the variants
    python scripts/classic_control.py --quick                                      # smoke run, prints only
"""

from __future__ import annotations

import argparse
import copy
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
from sb3_ertsq.experiment.baselines import RL_ZOO3_DQN
from sb3_ertsq.experiment.hyperparams import EXTRA_KEYS, default_hyperparams_file, load_hyperparams, resolve_hyperparams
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
DQN = "dqn"
NAMES = {**{algo: ALGORITHMS[algo].__name__ for algo in ALGOS}, DQN: "SB3 DQN (rl-zoo3)"}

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
    # the entries of sb3_ertsq/hyperparams/<algo>.yml for the env (scripts/tune_classic_control.py); DQN: rl-zoo3's
    "tuned": {algo: {} for algo in (*ALGOS, DQN)},
}


def tuned_settings(algo: str, env_id: str) -> dict[str, Any]:
    """The constructor arguments of ``sb3_ertsq/hyperparams/<algo>.yml`` for ``env_id`` (DQN: rl-zoo3's)."""
    if algo == DQN:
        return copy.deepcopy(RL_ZOO3_DQN[env_id])  # SB3 may keep and change policy_kwargs
    path = default_hyperparams_file(algo)
    entry, notice = load_hyperparams(path, env_id)
    if notice is not None:
        raise SystemExit(f"variant 'tuned': {notice} (run scripts/tune_classic_control.py first)")
    settings = resolve_hyperparams(ALGORITHMS[algo], entry, {})
    for key in EXTRA_KEYS:
        settings.pop(key, None)
    return settings


def settings_for(variant: str, algo: str, env_id: str) -> dict[str, Any]:
    """What ``algo`` is constructed with in ``variant`` on ``env_id``."""
    if variant == "tuned":
        return tuned_settings(algo, env_id)
    return {**ENVS[env_id]["grid"], **VARIANTS[variant].get(algo, {})}


def make_model(variant: str, algo: str, env_id: str, seed: int) -> Any:
    if algo == DQN:
        import torch
        from stable_baselines3 import DQN as SB3DQN

        torch.set_num_threads(1)  # one core per worker, as for the others
        return SB3DQN("MlpPolicy", env_id, seed=seed, device="cpu", **settings_for(variant, algo, env_id))
    return ALGORITHMS[algo](env_id, seed=seed, **settings_for(variant, algo, env_id))


def evaluate(model: Any, env_id: str, seed: int, episodes: int) -> float:
    """The mean return of ``episodes`` greedy episodes on an env seeded apart from training."""
    eval_env = Monitor(gym.make(env_id))
    eval_env.reset(seed=1_000_000 + seed)
    returns, _ = evaluate_policy(model, eval_env, n_eval_episodes=episodes, deterministic=True, return_episode_rewards=True)
    eval_env.close()
    return float(np.mean(returns))


def run_one(job: tuple[str, str, str, int, int, tuple[float, ...], int]) -> list[dict[str, Any]]:
    """Learn one (variant, algo, env, seed) up to each checkpoint (a multiple of ``unit`` steps) in turn and
    evaluate it greedily at each."""
    variant, algo, env_id, seed, unit, scales, eval_episodes = job
    model = make_model(variant, algo, env_id, seed)
    rows, seconds, done = [], 0.0, 0
    try:
        for scale in scales:
            budget = round(unit * scale)
            start = time.perf_counter()
            model.learn(budget - done, reset_num_timesteps=done == 0)
            seconds += time.perf_counter() - start
            done = budget
            tree = getattr(model, "tree_model", None)
            rows.append(
                {
                    "variant": variant,
                    "algo": algo,
                    "env": env_id,
                    "seed": seed,
                    "budget": budget,
                    "scale": scale,
                    "return": evaluate(model, env_id, seed, eval_episodes),
                    "seconds": seconds,
                    "steps_per_s": budget / seconds,
                    "leaves": tree.n_leaves if tree is not None else None,
                }
            )
    finally:
        if hasattr(model, "close"):
            model.close()
    return rows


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


def table(results: list[dict[str, Any]], variants: list[str], scales: list[float], algos: list[str]) -> str:
    """One table per env: a row per algorithm, a column per (variant, checkpoint)."""
    columns = [(variant, scale) for variant in variants for scale in scales]
    lines = []
    for env_id in ENVS:
        rows = [r for r in results if r["env"] == env_id]
        if not rows:
            continue
        spec = ENVS[env_id]
        names = [
            variant if len(scales) == 1 else f"{variant} @ {scale:g}x ({spec['budget'] * scale / 1000:g}k)"
            for variant, scale in columns
        ]
        lines += [
            f"### {env_id} ({spec['budget']:,} steps; rl-zoo3's benchmark of SB3 DQN with its settings: {spec['dqn']:g})",
            "",
            "| algorithm | " + " | ".join(names) + " |",
            "|---|" + "---|" * len(columns),
        ]
        for algo in [a for a in (*ALGOS, DQN) if a in algos]:
            cells = []
            for variant, scale in columns:
                mine = [r for r in rows if r["algo"] == algo and r["variant"] == variant and math.isclose(r["scale"], scale)]
                if not mine:
                    cells.append("—")
                    continue
                mean, low, high = t_interval([r["return"] for r in mine])
                speed = statistics.median(r["steps_per_s"] for r in mine)
                wall = statistics.median(r["seconds"] for r in mine)
                cells.append(f"**{mean:.1f}** [{low:.1f}, {high:.1f}] · {_seconds(wall)}, {_speed(speed)}")
            lines.append(f"| `{NAMES[algo]}` | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def _seconds(value: float) -> str:
    return f"{value:.0f} s" if value >= 10 else f"{value:.1f} s"


def _speed(value: float) -> str:
    return f"{value / 1000:.0f}k/s" if value >= 10_000 else f"{value / 1000:.1f}k/s"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--variants", nargs="+", default=["defaults", "old-defaults"], choices=sorted(VARIANTS))
    parser.add_argument("--algos", nargs="+", default=list(ALGOS), choices=[*ALGOS, DQN])
    parser.add_argument("--envs", nargs="+", default=list(ENVS), choices=list(ENVS))
    parser.add_argument("--seeds", type=int, default=5, help="training seeds per cell: first-seed, first-seed + 1, ...")
    parser.add_argument("--first-seed", type=int, default=0, help="1000 for seeds no sweep trial used (trials: 0..n-1)")
    parser.add_argument(
        "--checkpoints", nargs="+", type=float, default=[1.0], help="where to evaluate, as multiples of DQN's budget"
    )
    parser.add_argument("--dqn-checkpoints", nargs="+", type=float, default=None, help="DQN's (default: --checkpoints)")
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--key", default=None, help="the section of the page to write (default: from the variants)")
    parser.add_argument("--output", type=Path, default=DEFAULT_OUTPUT)
    parser.add_argument(
        "--resume", action="store_true", help="reuse the runs already recorded in runs/classic_control/<key>.jsonl"
    )
    parser.add_argument("--list", action="store_true", help="list the variants and exit")
    parser.add_argument(
        "--quick",
        action="store_true",
        help="one seed, 1,000 steps per checkpoint, QLearning and ERTSQ (and DQN if asked); prints only",
    )
    args = parser.parse_args()
    if args.list:
        for name, settings in VARIANTS.items():
            print(f"{name}: {json.dumps(settings)}")
        return
    if args.quick:
        args.seeds, args.eval_episodes, args.output = 1, 1, None
        args.algos = [algo for algo in args.algos if algo in ("qlearning", "ertsq", DQN)] or ["qlearning", "ertsq"]
    scales = sorted(set(args.checkpoints))
    dqn_scales = sorted(set(args.dqn_checkpoints or scales))

    seeds = range(args.first_seed, args.first_seed + args.seeds)
    order = [DQN, *ALGOS]  # the slowest first, so the workers end together
    jobs = [
        (
            variant,
            algo,
            env_id,
            seed,
            1_000 if args.quick else ENVS[env_id]["budget"],
            tuple(dqn_scales if algo == DQN else scales),
            args.eval_episodes,
        )
        for algo in order
        if algo in args.algos
        for env_id in args.envs
        for variant in args.variants
        if algo in VARIANTS[variant]
        for seed in seeds
    ]
    for variant, algo, env_id, *_ in jobs:
        settings_for(variant, algo, env_id)  # a missing tuned entry stops here, not in a worker
    key = args.key or "-".join(args.variants) + ("-x" + "-".join(f"{scale:g}" for scale in scales) if scales != [1.0] else "")
    log = ROOT / "runs" / "classic_control" / f"{key}.jsonl"
    done: dict[str, list[dict[str, Any]]] = {}
    if args.resume and log.exists():
        for line in log.read_text().splitlines():
            entry = json.loads(line)
            done[entry["job"]] = entry["rows"]
    todo = [job for job in jobs if json.dumps(job) not in done]
    if args.output is not None:
        log.parent.mkdir(parents=True, exist_ok=True)
        if not args.resume:
            log.write_text("")
    print(f"{len(jobs)} runs ({len(jobs) - len(todo)} recorded), {args.workers} workers", flush=True)

    def record(index: int, rows: list[dict[str, Any]]) -> None:
        done[json.dumps(todo[index])] = rows
        if args.output is not None:  # every finished run is on disk at once: a crash loses only the runs under way
            with open(log, "a") as handle:
                handle.write(json.dumps({"job": json.dumps(todo[index]), "rows": rows}) + "\n")
        first = rows[0]
        print(
            f"  {first['env']} {first['algo']} {first['variant']} seed {first['seed']}: "
            + ", ".join(f"{row['return']:.1f} at {row['budget']:,}" for row in rows),
            flush=True,
        )

    start = time.perf_counter()
    parallel_map(run_one, todo, args.workers, on_result=record)
    wall = time.perf_counter() - start
    results = [row for job in jobs for row in done[json.dumps(job)]]
    body = table(
        results, args.variants, scales if set(dqn_scales) <= set(scales) else sorted({*scales, *dqn_scales}), args.algos
    )
    print(body)
    if args.output is None:
        return
    command = "python scripts/classic_control.py " + " ".join(
        [f"--variants {' '.join(args.variants)}", f"--seeds {args.seeds}"]
        + ([f"--first-seed {args.first_seed}"] if args.first_seed else [])
        + ([f"--checkpoints {' '.join(f'{scale:g}' for scale in scales)}"] if scales != [1.0] else [])
        + ([f"--dqn-checkpoints {' '.join(f'{scale:g}' for scale in dqn_scales)}"] if args.dqn_checkpoints else [])
        + ([f"--algos {' '.join(args.algos)}"] if list(args.algos) != list(ALGOS) else [])
        + ([f"--envs {' '.join(args.envs)}"] if list(args.envs) != list(ENVS) else [])
    )
    at = " at " + ", ".join(f"{scale:g}x" for scale in scales) + " the budgets" if scales != [1.0] else ""
    resumed = len(jobs) - len(todo)
    header = (
        f"## {', '.join(args.variants)}{at}\n\n"
        f"Written by `{command}`, commit {git_commit()}, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
        f"{_describe(machine())}; {len(jobs)} runs in {wall / 60:.1f} min with {args.workers} workers"
        f"{f' ({resumed} of them recorded by earlier invocations with the same key, --resume)' if resumed else ''}. "
        f"Each cell: the mean greedy evaluation return over seeds {seeds[0]}-{seeds[-1]} ({args.eval_episodes} episodes "
        "each on an env seeded apart from training) [95% t-interval] · median wall time of learning up to the checkpoint "
        "(evaluation excluded), median steps/s."
    )
    update_section(args.output, key, header + "\n\n" + body, "Classic control: gymnasium's MountainCar, Acrobot, CartPole")
    raw = args.output.with_suffix(".json")
    previous = json.loads(raw.read_text()) if raw.exists() else {}
    previous[key] = results
    raw.write_text(json.dumps(previous, indent=1))


if __name__ == "__main__":
    main()
