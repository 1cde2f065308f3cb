"""Speed of gymnasium's toy-text envs through ``learn()``: the table methods against the env's own ``step``.

For ``FrozenLake-v1``, ``Taxi-v4``, ``CliffWalking-v1`` and ``Blackjack-v1`` (discrete observations: one table row
per value, through ``gym.make`` with its wrappers), side by side in interleaved rounds: the raw ``env.step`` loop (the
ceiling no learner over this env can pass) and ``learn()`` of QLearning, ERQLearning and DynaQ on the fast path, each
with ``CallbackList([CheckpointCallback, a counting callback])`` on every step. The cases, the rounds and the timing
are those of ``benchmarks/bench_gym_envs.py``. Results go to the ``toy-text`` section of docs/benchmarks.md
(``--quick``: a smoke run, written only with ``--output``).

MushroomRL's QLearning, the tabular anchor, is not measured: mushroom-rl 1.10.2 pins torch 2.5.1, numpy 1.24.4 and
matplotlib 3.10.1, so it does not install beside this package.

    python benchmarks/bench_toy_text.py [--rounds 7] [--quick] [--output FILE | -]
"""

from __future__ import annotations

import statistics
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_gym_envs import RAW, SEED, report_head, run_benchmark  # noqa: E402

from sb3_ertsq import DynaQ, ERQLearning, QLearning  # noqa: E402

# (env id, grid bounds (none: a discrete space), steps timed per case and round)
ENVS: list[tuple[str, Any, int]] = [
    ("FrozenLake-v1", None, 100_000),
    ("Taxi-v4", None, 100_000),
    ("CliffWalking-v1", None, 100_000),
    ("Blackjack-v1", None, 30_000),
]
# (key, label, algorithm, fast path, share of the env's steps)
LEARNERS: list[tuple[str, str, type, bool, float]] = [
    ("qlearning", "`QLearning.learn()`", QLearning, True, 1.0),
    ("erqlearning", "`ERQLearning.learn()`", ERQLearning, True, 1.0),
    ("dynaq", "`DynaQ.learn()`", DynaQ, True, 1.0),
]


def report(rates: dict[tuple[str, str], list[tuple[float, float]]], all_cases: list[Any], rounds: int, quick: bool) -> str:
    command = f"python benchmarks/bench_toy_text.py{' --quick' if quick else f' --rounds {rounds}'}"
    rows, ratio_rows = [], []
    for env_id, key, label, steps, _ in all_cases:
        wall = [w for w, _ in rates[(env_id, key)]]
        rows.append(
            f"| {label} | `{env_id}` | {steps:,} | {statistics.median(wall):,.0f} | {min(wall):,.0f} – {max(wall):,.0f} "
            f"| {1e6 / statistics.median(wall):.2f} |"
        )
        if key != RAW:
            per_round = [a[0] / b[0] for a, b in zip(rates[(env_id, key)], rates[(env_id, RAW)], strict=True)]
            ratio_rows.append(
                f"| {label} / raw `env.step` | `{env_id}` | {statistics.median(per_round):.2f} "
                f"| {min(per_round):.2f} – {max(per_round):.2f} |"
            )
    return "\n".join(
        [
            *report_head("Toy-text envs through learn()", "bench_toy_text.py", command, quick),
            "",
            f"### Env steps per second (median of {rounds}, round-robin)",
            "",
            "| case | env | steps timed | median steps/s | min – max | µs/step |",
            "|---|---|---|---|---|---|",
            *rows,
            "",
            "### learn() against the raw env.step loop (per round: the two cases timed in the same round)",
            "",
            "| ratio | env | median of per-round ratios | min – max |",
            "|---|---|---|---|",
            *ratio_rows,
            "",
            "### How measured",
            "",
            "As `benchmarks/bench_gym_envs.py`: one process, every case 500 steps untimed first, then the rounds with the "
            "cases round-robin, the order rotated by one each round; raw `env.step` is `gym.make(id)` stepped with "
            "precomputed random actions, resetting at episode ends. Each `learn()` case builds a fresh model (seed "
            f"{SEED}, the algorithm's defaults; a discrete space has one table row per value, so no bins) on the fast "
            "path (`GymVecEnv`: the env's `step`, then its values written into one float64 point and one compiled call) "
            "and times only `learn(n)`. MushroomRL's QLearning is not measured: mushroom-rl 1.10.2 pins torch 2.5.1, "
            "numpy 1.24.4 and matplotlib 3.10.1 and does not install beside this package.",
        ]
    )


def main(argv: list[str] | None = None) -> int:
    return run_benchmark(argv, report, "toy-text", ENVS, LEARNERS, bins=None)


if __name__ == "__main__":
    raise SystemExit(main())
