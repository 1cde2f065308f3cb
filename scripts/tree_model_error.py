"""How well ERTS-Q's tree model predicts the next state where it plans, on the paper's envs and on classic control.

ERTS-Q's planning update (Algorithm 4) bootstraps from Q at the tree's predicted next state i + μ (eq. 17), μ the
mean displacement of the leaf's samples for the action (eqs. 14-15). That update is only as good as Q(i + μ) is
close to Q at the real next state. For each env this script learns ERTS-Q with its entry (the paper's settings on
MountainCarEnv-v0 and MazeEnv-v0, the tile-coded tuned entries on gymnasium's classic control), then runs the
learnt ε-greedy policy for ``--transitions`` fresh real transitions (s, a, r, s') on an env seeded apart and
compares, for each, the tree's prediction with what happened:

- **same cell**: discrete(i + μ) == discrete(s') on the entry's grid (what a grid's planning update reads);
- **tiles shared**: the fraction of the k active tiles of i + μ that are active at s' (what a tile-coded one reads);
- **|Δ max Q|**: |max_a Q(i + μ, a) - max_a Q(s', a)|, the error the model puts into the planning target's
  bootstrap (before γ), next to **|max Q(s') - max Q(s)|**, how much the value changes over one real step;
- **error / step**: ‖i + μ - s'‖ over ‖s' - s‖ in the grid's units (1: the prediction is off by a whole step);
- **unknown**: the fraction of (s, a) whose leaf holds no sample for a (no planning update there).

Nothing here chooses or tunes anything; the seeds are the evaluation seeds of the experiments' specs.

    python scripts/tree_model_error.py            # 5 envs x 3 seeds (~6 min on 2 cores), into docs/classic-control.md
    python scripts/tree_model_error.py --quick    # 2,000 steps, 1 seed, 2 envs, printed only
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import sb3_ertsq  # noqa: F401  (registers the built-in envs)
from sb3_ertsq import ERTSQ
from sb3_ertsq.experiment.hyperparams import (
    EXTRA_KEYS,
    default_hyperparams_file,
    load_hyperparams,
    resolve_hyperparams,
)
from sb3_ertsq.experiment.protocol import parallel_map
from sb3_ertsq.experiment.provenance import git_commit, machine
from sb3_ertsq.experiment.report import update_section

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUTPUT = ROOT / "docs" / "classic-control.md"
# env -> (hyperparameter variant, steps): the paper's protocol budgets and DQN's budgets on classic control
CASES: dict[str, tuple[str | None, int]] = {
    "MountainCarEnv-v0": (None, 20_000),
    "MazeEnv-v0": (None, 20_000),
    "MountainCar-v0": ("tile_coding", 120_000),
    "Acrobot-v1": ("tile_coding", 100_000),
    "CartPole-v1": ("tile_coding", 50_000),
}
# CartPole's grid bounds, as experiments/classic-control-tiles.yml sets them
SETTINGS = {"CartPole-v1": {"bounds": [[-2.4, -3.0, -0.21, -3.5], [2.4, 3.0, 0.21, 3.5]]}}
METRICS = ("same_cell", "tiles_shared", "value_error", "value_step", "error_per_step", "unknown")


def entry(env_id: str, variant: str | None) -> dict[str, Any]:
    found, notice = load_hyperparams(default_hyperparams_file("ertsq", variant), env_id)
    if notice is not None:
        raise SystemExit(notice)
    settings = resolve_hyperparams(ERTSQ, found, SETTINGS.get(env_id, {}))
    for key in EXTRA_KEYS:
        settings.pop(key, None)
    return settings


def transitions(model: ERTSQ, env_id: str, n: int, seed: int) -> tuple[np.ndarray, ...]:
    """``n`` real transitions of the learnt ε-greedy policy: (s, a, r, s', terminated) arrays."""
    env = gym.make(env_id)
    rng = np.random.default_rng(seed)
    observation, _ = env.reset(seed=seed)
    states, actions, rewards, nexts, ends = [], [], [], [], []
    for _ in range(n):
        points, cells, _ = model.policy.observation_states(observation)
        action = int(model.policy.greedy_actions(points, cells)[0])
        if rng.random() < model.epsilon:
            action = int(rng.integers(env.action_space.n))  # type: ignore[attr-defined]
        following, reward, terminated, truncated, _ = env.step(action)
        states.append(observation)
        actions.append(action)
        rewards.append(reward)
        nexts.append(following)
        ends.append(terminated)
        observation = following
        if terminated or truncated:
            observation, _ = env.reset()
    env.close()
    as_float = lambda items: np.asarray(items, dtype=np.float64)  # noqa: E731
    return as_float(states), np.asarray(actions), as_float(rewards), as_float(nexts), np.asarray(ends)


def measure(job: tuple[str, int, int, int]) -> dict[str, Any]:
    """Learn ERTS-Q on one env and seed, then compare the tree's predictions with fresh real transitions."""
    env_id, seed, steps, n = job
    variant, _ = CASES[env_id]
    start = time.perf_counter()
    model = ERTSQ("TabularPolicy", env_id, seed=seed, **entry(env_id, variant))
    model.learn(steps)
    states, actions, _, nexts, ends = transitions(model, env_id, n, 10_000 + seed)
    tree, policy = model.tree_model, model.policy
    low, high = tree.low, tree.high
    keep = ~ends  # a terminal transition bootstraps from nothing
    predicted, known = np.empty_like(states), np.zeros(len(states), dtype=bool)
    for k in range(len(states)):
        known[k], mu, _, _ = tree.predict(np.clip(states[k], low, high), int(actions[k]))
        predicted[k] = np.clip(states[k] + mu, low, high)
    use = keep & known
    points_p, cells_p, _ = policy.observation_states(predicted[use])
    points_n, cells_n, _ = policy.observation_states(nexts[use])
    points_s, cells_s, _ = policy.observation_states(states[use])
    representation = policy.q_representation
    if representation.n_active > 1:
        rows_p, _ = representation.rows(points_p)
        rows_n, _ = representation.rows(points_n)
        shared = float(np.mean([np.isin(rows_p[k], rows_n[k]).mean() for k in range(len(rows_p))]))
    else:
        shared = float("nan")
    v_p = policy.action_values(points_p, cells_p).max(axis=1)
    v_n = policy.action_values(points_n, cells_n).max(axis=1)
    v_s = policy.action_values(points_s, cells_s).max(axis=1)
    unit = high - low
    error = np.linalg.norm((predicted[use] - nexts[use]) / unit, axis=1)
    step = np.linalg.norm((nexts[use] - states[use]) / unit, axis=1)
    return {
        "env": env_id,
        "seed": seed,
        "representation": "tile coding" if representation.n_active > 1 else "grid",
        "same_cell": float(np.mean(cells_p == cells_n)),
        "tiles_shared": shared,
        "value_error": float(np.mean(np.abs(v_p - v_n))),
        "value_step": float(np.mean(np.abs(v_n - v_s))),
        "error_per_step": float(np.median(error / np.maximum(step, 1e-12))),
        "unknown": float(np.mean(~known[keep])),
        "leaves": tree.n_leaves,
        "seconds": time.perf_counter() - start,
    }


def table(rows: list[dict[str, Any]]) -> str:
    lines = [
        "| env | Q | leaves | same cell | tiles shared | abs Δ max Q (model) | abs Δ max Q (one real step) "
        "| error / step (median) | unknown |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for env_id in dict.fromkeys(row["env"] for row in rows):
        mine = [row for row in rows if row["env"] == env_id]
        median = {name: statistics.median(row[name] for row in mine) for name in (*METRICS, "leaves")}
        shared = median["tiles_shared"]
        lines.append(
            f"| {env_id} | {mine[0]['representation']} | {median['leaves']:.0f} | {median['same_cell']:.2f} | "
            f"{'—' if shared != shared else f'{shared:.2f}'} | {median['value_error']:.3g} | "
            f"{median['value_step']:.3g} | {median['error_per_step']:.2f} | {median['unknown']:.3f} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", nargs="+", default=list(CASES), choices=list(CASES))
    parser.add_argument("--seeds", nargs="+", type=int, default=[1000, 1001, 1002])
    parser.add_argument("--transitions", type=int, default=2_000, help="fresh real transitions per run")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--quick", action="store_true", help="2,000 steps, one seed, two envs; printed only")
    parser.add_argument("--output", type=Path, default=DEFAULT_OUTPUT)
    args = parser.parse_args()
    if args.quick:
        args.envs, args.seeds, args.transitions = ["MountainCarEnv-v0", "CartPole-v1"], args.seeds[:1], 300
    jobs = [
        (env_id, seed, 2_000 if args.quick else CASES[env_id][1], args.transitions)
        for env_id in args.envs
        for seed in args.seeds
    ]
    start = time.perf_counter()
    rows = parallel_map(measure, jobs, args.workers)
    body = table(rows)
    print(body)
    if args.quick:
        return
    info = machine()
    header = (
        "## Where the tree's planning reads Q\n\n"
        f"Written by `python scripts/tree_model_error.py`, commit {git_commit()}, "
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {info['cpu']} ({info['usable_cores']} usable cores), "
        f"{(time.perf_counter() - start) / 60:.1f} min: ERTS-Q learnt with its entry (the paper's on the first two "
        f"envs, the tile-coded tuned one on classic control) on seeds {', '.join(map(str, args.seeds))}, then "
        f"{args.transitions:,} fresh real transitions of its ε-greedy policy per seed (terminal ones left out), each "
        "compared with the tree's prediction i + μ (eq. 17) for its (s, a). Medians over the seeds. *Same cell*: "
        "discrete(i + μ) = discrete(s'); *tiles shared*: the share of the active tiles of i + μ that are active at "
        "s'; *abs Δ max Q (model)*: the error the prediction puts into the planning target's bootstrap, next to "
        "*one real step*'s change of max Q; *error / step*: the prediction's distance from s' over the step's "
        "length s' - s; *unknown*: (s, a) whose leaf has no sample for a."
    )
    update_section(args.output, "tree-model-error", header + "\n\n" + body, "Classic control")


if __name__ == "__main__":
    main()
