"""What the readings of eq. 13's ΔQ cost per env step: ERTSQ's ``learn()`` with each ``delta_q``, side by side.

The predicted reading (the default since docs/study.md) asks the tree for the prediction of every action at each
planning update; the latest and accumulated readings read a stored ΔQ. Each round times every reading once on a warm
model (the paper's settings, ``sb3_ertsq/hyperparams/ertsq.yml``), in turn, so the machine's load falls on all of
them alike; the table gives the median over rounds and each reading's ratio to the latest one. Written to
``docs/benchmarks.md`` (section ``delta-q``).

    python benchmarks/bench_delta_q.py              # 7 rounds of 100,000 steps per env and reading
    python benchmarks/bench_delta_q.py --quick      # smoke run: 2 rounds of 2,000 steps, printed only
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from sb3_ertsq import ERTSQ
from sb3_ertsq.experiment import paper_hyperparams
from sb3_ertsq.experiment.provenance import machine
from sb3_ertsq.experiment.report import update_section

ROOT = Path(__file__).resolve().parents[1]
ENVS = ("MountainCarEnv-v0", "MazeEnv-v0")
READINGS = ("latest", "predicted", "accumulated")


def measure(rounds: int, steps: int) -> dict[tuple[str, str], list[float]]:
    """Steps/s of each (env, reading), one value per round; every model learns 2,000 steps before it is timed."""
    models = {
        (env_id, reading): ERTSQ(env_id, seed=0, **paper_hyperparams("ertsq", env_id, {"delta_q": reading})).learn(2_000)
        for env_id in ENVS
        for reading in READINGS
    }
    rates: dict[tuple[str, str], list[float]] = {key: [] for key in models}
    for _ in range(rounds):
        for key, model in models.items():
            start = time.perf_counter()
            model.learn(steps, reset_num_timesteps=False, log_interval=None)
            rates[key].append(steps / (time.perf_counter() - start))
    return rates


def table(rates: dict[tuple[str, str], list[float]]) -> str:
    lines = ["| env | delta_q | median steps/s | min – max | / latest |", "|---|---|---|---|---|"]
    for env_id in ENVS:
        base = statistics.median(rates[(env_id, "latest")])
        for reading in READINGS:
            values = rates[(env_id, reading)]
            median = statistics.median(values)
            lines.append(
                f"| `{env_id}` | `{reading}`{' (default)' if reading == 'predicted' else ''} | {median:,.0f} | "
                f"{min(values):,.0f} – {max(values):,.0f} | {median / base:.2f}x |"
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--steps", type=int, default=100_000)
    parser.add_argument("--quick", action="store_true", help="2 rounds of 2,000 steps, printed, not written")
    parser.add_argument("--output", type=Path, default=ROOT / "docs" / "benchmarks.md")
    args = parser.parse_args(argv)
    rounds, steps = (2, 2_000) if args.quick else (args.rounds, args.steps)
    body = table(measure(rounds, steps))
    info = machine()
    text = (
        "## The readings of eq. 13's ΔQ (ERTSQ, the paper's settings)\n\n"
        f"Written by `python benchmarks/bench_delta_q.py --rounds {rounds} --steps {steps}` on {info['cpu']} "
        f"({info['usable_cores']} usable cores), commit {info['commit']}, {info['date']}: median steps/s of `learn()` "
        f"over {rounds} rounds of {steps:,} steps, the readings timed in turn within each round.\n\n" + body
    )
    print(text)
    if not args.quick:
        update_section(args.output, "delta-q", text, "Benchmarks")


if __name__ == "__main__":
    main()
