"""The paper's protocol, timed: every round of ``experiments/paper.yml``'s six methods, chunked and step by step.

Each round is what ``sb3-ertsq experiment run`` does for it (``sb3_ertsq.experiment.engine.execute``): a fresh model
of the method on the env, seeded with the round's seed, learning its budget with the engine's ``EpisodeRecorder``,
which needs episode ends only, so ``learn()`` runs the steps between them in compiled chunks. The step-by-step mode
adds a callback without a declared period (``learn()`` then calls the callbacks on every step, the loop before
chunked learning). Both modes run the same rounds in ``--workers`` processes, one mode after the other, and record
the same episode lengths (checked). The report gives each mode's wall-clock time for the whole protocol and each
method's summed run time.

    python benchmarks/bench_protocol.py               # 40 rounds, both modes (~7 min on 2 cores); writes docs/benchmarks.md
    python benchmarks/bench_protocol.py --quick       # 2 rounds of a few episodes, printed only
"""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing
import time
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

from sb3_ertsq.experiment.engine.execute import make_model
from sb3_ertsq.experiment.engine.spec import Run, load_spec
from sb3_ertsq.experiment.protocol import EpisodeRecorder
from sb3_ertsq.experiment.provenance import git_commit, machine
from sb3_ertsq.experiment.report import update_section

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUTPUT = ROOT / "docs" / "benchmarks.md"
SPEC = ROOT / "experiments" / "paper.yml"
# the paper's six methods (Figs. 9 and 12)
METHODS = ("qlearning", "erqlearning-time", "erqlearning-reward", "dynaq", "treedynaq", "ertsq")


class EveryStep(BaseCallback):
    """A callback without a declared period: ``learn()`` calls it on every step (sb3_ertsq.callbacks.periods)."""

    def _on_step(self) -> bool:
        return True


def run_round(run: Run, step_by_step: bool) -> tuple[str, str, float, list[int]]:
    """One round as the experiment engine runs it: (method, env, seconds, episode lengths)."""
    import sb3_ertsq.envs  # noqa: F401  (registers the built-in envs in a fresh worker)

    model = make_model(run)
    recorder = EpisodeRecorder(max_episodes=run.env.episodes)
    callback: Any = [recorder, EveryStep()] if step_by_step else recorder
    start = time.perf_counter()
    model.learn(run.env.total_timesteps, callback=callback, log_interval=None)
    seconds = time.perf_counter() - start
    model.close()
    return run.method, run.env.env_id, seconds, recorder.lengths


def protocol(runs: list[Run], step_by_step: bool, workers: int) -> tuple[float, list[tuple[str, str, float, list[int]]]]:
    """The wall-clock time of every round in ``workers`` processes, and each round's result."""
    context = multiprocessing.get_context("forkserver")
    start = time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        results = list(pool.map(run_round, runs, [step_by_step] * len(runs)))
    return time.perf_counter() - start, results


def warm_up(runs: list[Run]) -> None:
    """A few steps of each method on each env here (numba loads or compiles every kernel into the cache)."""
    seen = set()
    for run in runs:
        if (run.method, run.env.env_id) in seen:
            continue
        seen.add((run.method, run.env.env_id))
        model = make_model(run)
        model.learn(300, callback=EpisodeRecorder())
        model.learn(300, callback=[EpisodeRecorder(), EveryStep()])
        model.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=40, help="rounds (seeds) per method and env (the paper: 40)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--quick", action="store_true", help="2 rounds of 3 episodes; printed only")
    parser.add_argument("--output", type=Path, default=DEFAULT_OUTPUT)
    args = parser.parse_args()
    spec = load_spec(SPEC).narrowed(methods=METHODS, n_seeds=2 if args.quick else args.rounds)
    if args.quick:
        envs = {key: dataclasses.replace(env, episodes=3) for key, env in spec.envs.items()}
        spec = dataclasses.replace(spec, envs=envs)
    runs = spec.runs()
    warm_up(runs)
    timings, outcomes = {}, {}
    for step_by_step in (False, True):
        timings[step_by_step], outcomes[step_by_step] = protocol(runs, step_by_step, args.workers)
    for chunked, stepped in zip(outcomes[False], outcomes[True], strict=True):
        if chunked[3] != stepped[3]:
            raise RuntimeError(f"{chunked[0]} on {chunked[1]}: the episode lengths differ between the modes")
    per_method: dict[str, dict[bool, float]] = defaultdict(lambda: {False: 0.0, True: 0.0})
    for step_by_step, results in outcomes.items():
        for method, _, seconds, _ in results:
            per_method[method][step_by_step] += seconds
    lines = [
        "| method | step by step: run time, s | chunked: run time, s | step by step / chunked |",
        "|---|---|---|---|",
    ]
    for method in METHODS:
        before, after = per_method[method][True], per_method[method][False]
        lines.append(f"| {spec.methods[method].label} | {before:.1f} | {after:.1f} | {before / after:.1f}x |")
    before, after = timings[True], timings[False]
    lines.append(f"| **the protocol, wall clock on {args.workers} workers** | **{before:.1f}** | **{after:.1f}** | "
                 f"**{before / after:.1f}x** |")  # fmt: skip
    body = "\n".join(lines)
    print(body)
    if args.quick:
        return
    info = machine()
    header = (
        "## The paper's protocol: chunked and step by step\n\n"
        f"Written by `python benchmarks/bench_protocol.py`, commit {git_commit()}, "
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {info['cpu']} ({info['usable_cores']} usable cores). "
        f"Every round of `experiments/paper.yml`'s six methods ({args.rounds} rounds of 200 mountain-car and 500 maze "
        f"episodes each, {len(runs)} runs) as the experiment engine runs it (a fresh model, the round's seed, the "
        "engine's `EpisodeRecorder`), in "
        f"{args.workers} worker processes: chunked (the recorder declares that only episode ends matter) and step by "
        "step (a callback without a declared period added: the loop before chunked learning), one mode after the "
        "other; both record the same episode lengths (checked). Run time: the rounds' `learn()` times summed; the "
        "last row: the wall clock of all rounds, workers included."
    )
    update_section(args.output, "protocol", header + "\n\n" + body, "Benchmarks")


if __name__ == "__main__":
    main()
