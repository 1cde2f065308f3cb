"""Does Dyna-Q's sample model help on a stochastic env? FrozenLake-v1 (slippery: a move goes the intended way or one
of the two sideways, a third each), DynaQ with Algorithm 1's last-seen model against ``transition_model="sample"``,
Q-learning beside them; the same settings for every method (the library's defaults, at two step sizes β fixed
beforehand: nothing tuned), the same seeds.

Each seed trains each method for ``--steps`` steps, then runs its greedy policy for ``--eval-episodes`` episodes on
env seeds of its own; the figure is the success rate (the goal reached). The methods share the training seeds, so they
are compared by the paired difference per seed: its mean and 95% bootstrap interval. The seeds (1000 and on) were
used for nothing else.

    python scripts/stochastic_dyna.py                 # 30 seeds x 20,000 steps, β 0.5 and 0.1; writes docs/stochastic-envs.md
    python scripts/stochastic_dyna.py --quick         # 3 seeds of 2,000 steps, printed only
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sb3_ertsq import DynaQ, QLearning  # noqa: E402
from sb3_ertsq.experiment.protocol import paired_interval  # noqa: E402
from sb3_ertsq.experiment.provenance import cpu_name, git_commit  # noqa: E402
from sb3_ertsq.experiment.report import update_section  # noqa: E402

ENV_ID = "FrozenLake-v1"
FIRST_SEED = 1000
METHODS = {
    "QLearning": lambda seed, beta: QLearning(ENV_ID, seed=seed, learning_rate=beta),
    "DynaQ (last-seen model)": lambda seed, beta: DynaQ(ENV_ID, seed=seed, learning_rate=beta),
    "DynaQ (sample model)": lambda seed, beta: DynaQ(ENV_ID, seed=seed, learning_rate=beta, transition_model="sample"),
}
# β: the library's default, and the step size of Sutton & Barto's Dyna maze example (section 8.2), both fixed
# beforehand; nothing else is varied
LEARNING_RATES = (0.5, 0.1)
PAIRS = [("DynaQ (sample model)", "DynaQ (last-seen model)"), ("DynaQ (sample model)", "QLearning")]


def success_rate(q_table: np.ndarray, episodes: int, seed: int) -> float:
    """The share of ``episodes`` greedy episodes that reach the goal (reward 1), on env seeds from ``seed``."""
    env = gym.make(ENV_ID)
    wins = 0
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        done = False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(int(np.argmax(q_table[int(obs)])))
            done = terminated or truncated
        wins += float(reward) > 0
    env.close()
    return wins / episodes


def run(n_seeds: int, steps: int, eval_episodes: int, beta: float) -> tuple[dict[str, np.ndarray], float]:
    start = time.perf_counter()
    rates = {name: np.zeros(n_seeds) for name in METHODS}
    for i in range(n_seeds):
        seed = FIRST_SEED + i
        for name, make in METHODS.items():
            model = make(seed, beta).learn(steps)
            rates[name][i] = success_rate(model.q_table, eval_episodes, seed=10**6 + 1000 * seed)
    return rates, time.perf_counter() - start


def report(rates: dict[str, np.ndarray], steps: int, eval_episodes: int, beta: float, seconds: float) -> str:
    rng = np.random.default_rng(0)
    n = len(next(iter(rates.values())))
    lines = [
        f"FrozenLake-v1 (4x4, slippery), {n} seeds ({FIRST_SEED}-{FIRST_SEED + n - 1}), {steps:,} training steps each, "
        f"greedy success rate over {eval_episodes} episodes; β {beta}, the library's defaults otherwise (γ 0.99, ε 0.1, "
        "N 5 for DynaQ). "
        f"{seconds:.0f} s on {cpu_name()}, commit {git_commit()}.",
        "",
        "| method | success rate, mean over seeds | min - max |",
        "|---|---|---|",
    ]
    for name, values in rates.items():
        lines.append(f"| {name} | {values.mean():.3f} | {values.min():.3f} - {values.max():.3f} |")
    lines += ["", "| paired difference (same seeds) | mean | 95% bootstrap interval | seeds where the first is better |",
              "|---|---|---|---|"]  # fmt: skip
    for first, second in PAIRS:
        differences = rates[first] - rates[second]
        low, high = paired_interval(differences, rng)
        better = int((differences > 0).sum())
        lines.append(f"| {first} - {second} | {differences.mean():+.3f} | [{low:+.3f}, {high:+.3f}] | {better} of {n} |")
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=30)
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--eval-episodes", type=int, default=500)
    parser.add_argument("--quick", action="store_true", help="3 seeds of 2,000 steps, 50 evaluation episodes; prints only")
    parser.add_argument("--out", default=str(ROOT / "docs" / "stochastic-envs.md"))
    args = parser.parse_args()
    if args.quick:
        args.seeds, args.steps, args.eval_episodes = 3, 2_000, 50
    for beta in LEARNING_RATES[:1] if args.quick else LEARNING_RATES:
        rates, seconds = run(args.seeds, args.steps, args.eval_episodes, beta)
        text = report(rates, args.steps, args.eval_episodes, beta, seconds)
        print(text + "\n")
        if not args.quick:
            update_section(Path(args.out), f"frozen-lake-beta-{beta}", text, "Stochastic envs")
            print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
