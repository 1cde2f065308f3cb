"""Speed of gymnasium's toy-text envs through ``learn()``: the table methods against the env's own ``step``.

For ``FrozenLake-v1``, ``Taxi-v4``, ``CliffWalking-v1`` and ``Blackjack-v1`` (discrete observations: one table row
per value, through ``gym.make`` with its wrappers), side by side in interleaved rounds: the raw ``env.step`` loop (the
ceiling no learner over this env can pass) and ``learn()`` of QLearning, ERQLearning and DynaQ on the fast path, each
with ``CallbackList([CheckpointCallback, a counting callback])`` on every step. The cases, the rounds and the timing
are those of ``benchmarks/bench_gym_envs.py``. Results go to the ``toy-text`` section of docs/benchmarks.md
(``--quick``: a smoke run, written only with ``--output``).

MushroomRL's QLearning, the tabular anchor, runs beside them in the same rounds with ``--mushroom-python PATH``: an
interpreter that has mushroom-rl, serving ``benchmarks/mushroom_qlearning.py`` (mushroom-rl 1.10.2 pins torch 2.5.1,
numpy 1.24.4 and matplotlib 3.10.1, so it does not install beside this package; :data:`MUSHROOM_SETUP` installs it
without its pins in a venv of its own).

    python benchmarks/bench_toy_text.py [--rounds 7] [--quick] [--output FILE | -] [--mushroom-python PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from collections.abc import Callable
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


MUSHROOM = "mushroom"
MUSHROOM_LABEL = "MushroomRL `QLearning` (`Core.learn`)"
# a venv for the comparison: mushroom-rl without its exact pins, and what it imports
MUSHROOM_SETUP = (
    "python -m venv .mushroom && .mushroom/bin/pip install --no-deps mushroom-rl==1.10.2 && .mushroom/bin/pip install "
    "numpy scipy tqdm gymnasium==1.4.0 opencv-python-headless scikit-learn matplotlib pygame torch==2.13.0"
)


class MushroomServer:
    """``benchmarks/mushroom_qlearning.py`` in the interpreter ``python``, kept running across rounds: each case is one
    request (a fresh agent, ``steps`` steps timed there)."""

    def __init__(self, python: str) -> None:
        self.process = subprocess.Popen(
            # (absolute, not resolved: a venv's python is a link to the base interpreter)
            [os.path.abspath(python), str(ROOT / "benchmarks" / "mushroom_qlearning.py")],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=ROOT / "benchmarks",
        )  # fmt: skip

    def run(self, env_id: str, steps: int) -> tuple[float, float]:
        assert self.process.stdin is not None and self.process.stdout is not None
        self.process.stdin.write(f"{env_id} {steps}\n")
        self.process.stdin.flush()
        line = self.process.stdout.readline()
        if not line:
            raise RuntimeError(f"benchmarks/mushroom_qlearning.py ended without a reply (exit {self.process.wait()})")
        reply = json.loads(line)
        return float(reply["wall"]), float(reply["cpu"])

    def cases(self, env_id: str) -> list[tuple[str, str, float, Callable[[int], tuple[float, float]]]]:
        return [(MUSHROOM, MUSHROOM_LABEL, 0.2, lambda steps: self.run(env_id, steps))]

    def close(self) -> None:
        if self.process.stdin is not None:
            self.process.stdin.close()
        self.process.wait(timeout=60)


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
    mushroom = any(key == MUSHROOM for _, key, _, _, _ in all_cases)
    command += " --mushroom-python .mushroom/bin/python" if mushroom else ""
    if mushroom:
        for env_id in dict.fromkeys(case[0] for case in all_cases):
            per_round = [a[0] / b[0] for a, b in zip(rates[(env_id, "qlearning")], rates[(env_id, MUSHROOM)], strict=True)]
            ratio_rows.append(
                f"| `QLearning.learn()` / {MUSHROOM_LABEL} | `{env_id}` | {statistics.median(per_round):.1f} "
                f"| {min(per_round):.1f} – {max(per_round):.1f} |"
            )
    how_mushroom = (
        "MushroomRL's `QLearning` (mushroom-rl 1.10.2; β 0.5, ε-greedy 0.1, γ 0.99, as this package's defaults) runs "
        "in its own interpreter (`benchmarks/mushroom_qlearning.py`, kept running across the rounds: each case a fresh "
        "agent on `gym.make(id)` behind MushroomRL's `Environment`, the time limit as its horizon, timed around "
        "`Core.learn(n_steps=n, n_steps_per_fit=1)` there), at a fifth of the steps of the other cases. It does not "
        "install beside this package (mushroom-rl 1.10.2 pins torch 2.5.1, numpy 1.24.4, matplotlib 3.10.1); the venv "
        f"of this run was made by `{MUSHROOM_SETUP}`."
        if mushroom
        else "MushroomRL's QLearning was not measured in this run (`--mushroom-python` names an interpreter that has "
        f"it; mushroom-rl 1.10.2 does not install beside this package: `{MUSHROOM_SETUP}`)."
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
            "and times only `learn(n)`. " + how_mushroom,
        ]
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("--mushroom-python", default=None)
    known, rest = parser.parse_known_args(argv)
    if known.mushroom_python is None:
        return run_benchmark(rest, report, "toy-text", ENVS, LEARNERS, bins=None)
    server = MushroomServer(known.mushroom_python)
    try:
        return run_benchmark(rest, report, "toy-text", ENVS, LEARNERS, bins=None, extra=server.cases)
    finally:
        server.close()


if __name__ == "__main__":
    raise SystemExit(main())
