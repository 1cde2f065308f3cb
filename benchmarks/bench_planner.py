"""Where to plan: ERTS-Q's ``learn()`` with ``planner="inline"``, ``"lockstep"`` and ``"async"``, side by side.

Speed: for each case, one warm model per mode (its planner process started and its kernels loaded by a first
``learn()``), timed round-robin for ``--rounds`` rounds of ``learn(steps, reset_num_timesteps=False)``, the order
of the modes rotating each round. Reported: the median steps/s, each mode's ratio to inline (of the medians, and the
range of the per-round ratios), the planning updates per real step achieved, and the learner's share of time spent
waiting for the planner. Cases: the maze with T = 15 and the mountain car with T = 5 on the native VecEnv (the
paper's settings, ``sb3_ertsq/hyperparams/ertsq.yml``), and the mountain car through ``gym.make`` and SB3's
``DummyVecEnv`` (~20 µs a step: a user's Python env).

Sample efficiency: the paper's protocol (``--protocol-rounds`` rounds, default 40) for inline and async on both envs:
episodes until the round-average episode length reaches the paper's threshold, with 95% bootstrap intervals.

    python benchmarks/bench_planner.py                       # writes its section of docs/benchmarks.md
    python benchmarks/bench_planner.py --quick --output -    # smoke run
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np

from sb3_ertsq import ERTSQ
from sb3_ertsq.experiment.hyperparams import EXTRA_KEYS, load_hyperparams
from sb3_ertsq.experiment.protocol import bootstrap_episodes_to_threshold, run_round
from sb3_ertsq.experiment.provenance import machine
from sb3_ertsq.experiment.registry import PAPER_PROTOCOL
from sb3_ertsq.experiment.report import update_section
from sb3_ertsq.vec_env.env_util import make_dummy_vec_env

ROOT = Path(__file__).resolve().parents[1]
MODES = ("inline", "lockstep", "async")
# (label, env id, through gym.make + DummyVecEnv, timed steps per round)
CASES = (
    ("`MazeEnv-v0`, T = 15, native VecEnv", "MazeEnv-v0", False, 200_000),
    ("`MountainCarEnv-v0`, T = 5, native VecEnv", "MountainCarEnv-v0", False, 300_000),
    ("`MountainCarEnv-v0`, T = 5, `gym.make` + DummyVecEnv (~20 µs a step)", "MountainCarEnv-v0", True, 40_000),
)


def settings(env_id: str) -> dict[str, Any]:
    entry, _ = load_hyperparams(ROOT / "sb3_ertsq" / "hyperparams" / "ertsq.yml", env_id)
    entry = dict(entry)
    for key in EXTRA_KEYS:
        entry.pop(key, None)
    return entry


def speed(rounds: int, scale: float) -> tuple[list[str], list[str]]:
    rows, ratio_rows = [], []
    for label, env_id, python_env, steps in CASES:
        steps = max(1000, int(steps * scale))
        models = {}
        for mode in MODES:
            env: Any = make_dummy_vec_env(env_id, settings(env_id).get("bins")) if python_env else env_id
            models[mode] = ERTSQ(env, seed=0, planner=mode, **settings(env_id))
            models[mode].learn(2000)
        rates: dict[str, list[float]] = {mode: [] for mode in MODES}
        ratios: dict[str, list[float]] = {mode: [] for mode in MODES}
        extra: dict[str, list[dict[str, float]]] = {mode: [] for mode in MODES}
        for r in range(rounds):
            order = MODES[r % 3 :] + MODES[: r % 3]
            this_round = {}
            for mode in order:
                model = models[mode]
                start = time.perf_counter()
                model.learn(steps, reset_num_timesteps=False)
                this_round[mode] = steps / (time.perf_counter() - start)
                planner = model._session.planner if model._session is not None else None
                if planner is not None:
                    extra[mode].append(planner.statistics())
            for mode in MODES:
                rates[mode].append(this_round[mode])
                ratios[mode].append(this_round[mode] / this_round["inline"])
            print(label, {m: f"{v:,.0f}" for m, v in this_round.items()}, flush=True)
        for mode in MODES:
            stats = extra[mode]
            per_step = statistics.median(s["planner/updates_per_step"] for s in stats) if stats else float("nan")
            waiting = statistics.median(s["planner/learner_wait_fraction"] for s in stats) if stats else 0.0
            rows.append(
                f"| {label} | {mode} | {steps:,} | {statistics.median(rates[mode]):,.0f} | "
                f"{min(rates[mode]):,.0f} – {max(rates[mode]):,.0f} | "
                f"{'—' if mode == 'inline' else f'{per_step:g}'} | {'—' if mode == 'inline' else f'{waiting:.0%}'} |"
            )
            if mode != "inline":
                ratio_rows.append(
                    f"| {label} | {mode} / inline | "
                    f"{statistics.median(rates[mode]) / statistics.median(rates['inline']):.2f}x | "
                    f"{min(ratios[mode]):.2f}x – {max(ratios[mode]):.2f}x |"
                )
            models[mode].close()
    return rows, ratio_rows


def sample_efficiency(rounds: int, episodes_scale: float) -> list[str]:
    rows = []
    for env_id, protocol in PAPER_PROTOCOL.items():
        episodes = max(5, int(protocol.episodes * episodes_scale))
        for mode in ("inline", "async"):
            start = time.perf_counter()
            lengths = np.stack(
                [
                    run_round(
                        "ertsq", env_id, {**settings(env_id), "planner": mode}, episodes, seed, protocol.max_episode_steps
                    ).lengths
                    for seed in range(rounds)
                ]
            )
            point, low, high = bootstrap_episodes_to_threshold(lengths, protocol.threshold)
            never = f"> {episodes}"
            shown = never if point > episodes else f"{point:.0f}"
            band = f"[{low:.0f}, {never if high > episodes else f'{high:.0f}'}]"
            rows.append(
                f"| `{env_id}` | {mode} | {rounds} | {shown} {band} | {lengths[:, -10:].mean():.0f} | "
                f"{time.perf_counter() - start:.0f} s |"
            )
            print(rows[-1], flush=True)
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=5, help="speed rounds (default 5)")
    parser.add_argument("--protocol-rounds", type=int, default=40, help="rounds of the paper's protocol (default 40)")
    parser.add_argument("--quick", action="store_true", help="smoke run: small budgets, 2 rounds of each")
    parser.add_argument("--output", default=str(ROOT / "docs" / "benchmarks.md"), help="report file, or - for stdout")
    args = parser.parse_args(argv)
    rounds, protocol_rounds = (2, 2) if args.quick else (args.rounds, args.protocol_rounds)
    info = machine()
    rows, ratio_rows = speed(rounds, 0.02 if args.quick else 1.0)
    efficiency = sample_efficiency(protocol_rounds, 0.04 if args.quick else 1.0)
    text = "\n".join(
        [
            "## Planner process: inline, lockstep, async",
            "",
            f"`python benchmarks/bench_planner.py{' --quick' if args.quick else ''}` on {info['cpu']} "
            f"({info['usable_cores']} usable cores), commit {info['commit']}, {info['date']}. ERTS-Q with the paper's "
            "settings; every model warm (planner started, kernels loaded) before timing; the modes round-robin.",
            "",
            f"### learn() steps per second (median of {rounds})",
            "",
            "| case | planner | steps timed | median steps/s | min – max | planning updates per real step | "
            "learner waiting for the planner |",
            "|---|---|---|---|---|---|---|",
            *rows,
            "",
            "### Ratios to inline (measured in the same rounds)",
            "",
            "| case | ratio | of medians | per-round min – max |",
            "|---|---|---|---|",
            *ratio_rows,
            "",
            "### Sample efficiency: the paper's protocol",
            "",
            "Episodes until the round-average episode length reaches the paper's threshold (600 steps on the mountain "
            "car, 1000 in the maze), with a 95% bootstrap interval over rounds; the mean length of the last 10 episodes.",
            "",
            "| env | planner | rounds | episodes to threshold [95% CI] | last-10 mean length | wall time |",
            "|---|---|---|---|---|---|",
            *efficiency,
        ]
    )
    if args.output == "-":
        print(text)
    else:
        update_section(Path(args.output), "planner", text, "Benchmarks")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
