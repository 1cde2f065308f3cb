"""Speed of gymnasium's classic-control envs through ``learn()``: the fast path against the env's own ``step``.

For ``MountainCar-v0``, ``Acrobot-v1`` and ``CartPole-v1`` (through ``gym.make``, with its wrappers), side by side in
interleaved rounds:

- raw ``env.step``: a loop of ``env.step(a)`` over precomputed random actions, resetting at episode ends — the
  ceiling that no learner over this env can pass;
- ``QLearning.learn()`` and ``ERTSQ.learn()`` through the fast path (a ``gym.make`` env: ``GymVecEnv``) and through
  the general path (``make_dummy_vec_env``: ``DummyVecEnv([DiscretizeObservation(Monitor(env))])``), each with
  ``CallbackList([CheckpointCallback, a counting callback])`` on every step (checked to run once a step).

The target: ``QLearning.learn()`` on ``CartPole-v1`` at >= 70% of the raw ``env.step`` rate measured in the same
rounds. Results go to the ``gym-envs`` section of docs/benchmarks.md (``--quick``: a smoke run, written only with
``--output``).

    python benchmarks/bench_gym_envs.py [--rounds 7] [--quick] [--output FILE | -]
"""

from __future__ import annotations

import argparse
import functools
import statistics
import tempfile
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback

from sb3_ertsq import ERTSQ, QLearning
from sb3_ertsq.experiment.provenance import machine, versions
from sb3_ertsq.experiment.report import update_section
from sb3_ertsq.vec_env.env_util import make_dummy_vec_env

ROOT = Path(__file__).resolve().parents[1]
SEED = 0
BINS = 10
TARGET_RATIO = 0.70
# (env id, grid bounds (None: the observation space's), steps timed per case and round)
ENVS: list[tuple[str, Any, int]] = [
    ("MountainCar-v0", None, 100_000),
    ("Acrobot-v1", None, 30_000),
    # CartPole's velocities are unbounded: ±3 and ±3.5 hold nearly every state a learner visits
    ("CartPole-v1", ([-4.8, -3.0, -0.42, -3.5], [4.8, 3.0, 0.42, 3.5]), 100_000),
]
# (key, label, algorithm, fast path?, share of the env's steps)
LEARNERS: list[tuple[str, str, type, bool, float]] = [
    ("qlearning", "`QLearning.learn()`, fast path", QLearning, True, 1.0),
    ("qlearning-dummy", "`QLearning.learn()`, DummyVecEnv path", QLearning, False, 0.5),
    ("ertsq", "`ERTSQ.learn()`, fast path", ERTSQ, True, 0.5),
    ("ertsq-dummy", "`ERTSQ.learn()`, DummyVecEnv path", ERTSQ, False, 0.25),
]
RAW = "raw"
RATIOS = [
    ("QLearning fast path / raw `env.step`", "qlearning", RAW),
    ("QLearning fast path / DummyVecEnv path", "qlearning", "qlearning-dummy"),
    ("ERTSQ fast path / raw `env.step`", "ertsq", RAW),
    ("ERTSQ fast path / DummyVecEnv path", "ertsq", "ertsq-dummy"),
]


class Counting(BaseCallback):
    def _on_step(self) -> bool:
        return True


def raw_steps(env_id: str, steps: int) -> tuple[float, float]:
    """Wall and CPU seconds of ``steps`` calls of ``gym.make(env_id).step`` (precomputed actions, resets included)."""
    env = gym.make(env_id)
    env.reset(seed=SEED)
    env.action_space.seed(SEED)
    actions = [env.action_space.sample() for _ in range(steps)]
    step, reset = env.step, env.reset
    wall, cpu = time.perf_counter(), time.process_time()
    for action in actions:
        _, _, terminated, truncated, _ = step(action)
        if terminated or truncated:
            reset()
    elapsed = time.perf_counter() - wall, time.process_time() - cpu
    env.close()
    return elapsed


def learn_steps(
    algo: type, env_id: str, bounds: Any, fast: bool, steps: int, *, workdir: Path, bins: int | None = BINS
) -> tuple[float, float]:
    """Wall and CPU seconds of ``learn(steps)`` of a fresh model (only the learn call is timed; ``bins`` None for a
    discrete space, which has one cell per value)."""
    env: Any = gym.make(env_id) if fast else make_dummy_vec_env(env_id, bins, bounds)
    model = algo(env, bins=bins, bounds=bounds, seed=SEED)
    counting = Counting()
    callback = CallbackList([CheckpointCallback(save_freq=10**9, save_path=str(workdir)), counting])
    wall, cpu = time.perf_counter(), time.process_time()
    model.learn(steps, callback=callback, log_interval=None)
    elapsed = time.perf_counter() - wall, time.process_time() - cpu
    if counting.n_calls != steps:
        raise RuntimeError(f"the callback ran {counting.n_calls} times in {steps} steps")
    model.close()
    env.close()
    return elapsed


# A case that is not one of this package's learners (another library's, in another process): per env id, its
# (key, label, share of the env's steps, run(steps) -> (wall, CPU seconds))
ExtraCases = Callable[[str], list[tuple[str, str, float, Callable[[int], tuple[float, float]]]]]


def cases(
    scale: float, workdir: Path, envs: list[Any] = ENVS, learners: list[Any] = LEARNERS, bins: int | None = BINS,
    extra: ExtraCases | None = None,
) -> list[tuple[str, str, str, int, Callable[[int], tuple[float, float]]]]:  # fmt: skip
    """(env id, key, label, steps, run(steps)) of every case."""
    out: list[tuple[str, str, str, int, Callable[[int], tuple[float, float]]]] = []
    for env_id, bounds, steps in envs:
        n = max(500, int(steps * scale))
        out.append((env_id, RAW, "raw `env.step` (gym.make)", n, functools.partial(raw_steps, env_id)))
        for key, label, algo, fast, share in learners:
            run: Callable[[int], tuple[float, float]] = functools.partial(
                learn_steps, algo, env_id, bounds, fast, workdir=workdir, bins=bins
            )
            out.append((env_id, key, label, max(500, int(n * share)), run))
        for key, label, share, run in extra(env_id) if extra is not None else []:
            out.append((env_id, key, label, max(500, int(n * share)), run))
    return out


def measure(
    rounds: int, scale: float, envs: list[Any] = ENVS, learners: list[Any] = LEARNERS, bins: int | None = BINS,
    extra: ExtraCases | None = None,
) -> tuple[dict[tuple[str, str], list[tuple[float, float]]], list[Any]]:  # fmt: skip
    """Steps/s (wall, CPU) of every case in every round; the cases round-robin, the order rotated each round."""
    with tempfile.TemporaryDirectory() as tmp:
        all_cases = cases(scale, Path(tmp), envs, learners, bins, extra)
        # untimed warm-up: numba compiles or loads every kernel, gymnasium builds its envs once
        for _, _, _, _, run in all_cases:
            run(500)
        rates: dict[tuple[str, str], list[tuple[float, float]]] = {(c[0], c[1]): [] for c in all_cases}
        for r in range(rounds):
            shift = r % len(all_cases)
            for env_id, key, _, steps, run in all_cases[shift:] + all_cases[:shift]:
                wall, cpu = run(steps)
                rates[(env_id, key)].append((steps / wall, steps / cpu))
    return rates, all_cases


def report_head(title: str, script: str, command: str, quick: bool) -> list[str]:
    """The lines every benchmark report opens with: its title, the command that wrote it, the machine and versions."""
    info, packages = machine(), versions()
    return [
        f"## {title}",
        "",
        f"Written by `benchmarks/{script}`; do not edit by hand, rerun it. Command:",
        "",
        f"```bash\n{command}\n```",
        "",
        *(["**Quick smoke run: budgets too small for the figures to mean anything.**", ""] if quick else []),
        f"Machine: {info['cpu']}, {info['usable_cores']} usable of {info['logical_cores']} logical cores, "
        f"{info['os']}, Python {info['python']}; "
        + ", ".join(f"{name} {version}" for name, version in packages.items())
        + f"; commit {info['commit']}; {info['date']}.",
    ]


def report(rates: dict[tuple[str, str], list[tuple[float, float]]], all_cases: list[Any], rounds: int, quick: bool) -> str:
    command = f"python benchmarks/bench_gym_envs.py{' --quick' if quick else f' --rounds {rounds}'}"
    rows = []
    for env_id, key, label, steps, _ in all_cases:
        wall = [w for w, _ in rates[(env_id, key)]]
        cpu = [c for _, c in rates[(env_id, key)]]
        rows.append(
            f"| {label} | `{env_id}` | {steps:,} | {statistics.median(wall):,.0f} | {min(wall):,.0f} – {max(wall):,.0f} "
            f"| {1e6 / statistics.median(wall):.2f} | {statistics.median(cpu):,.0f} |"
        )
    ratio_rows, verdict = [], ""
    for env_id, _, _ in ENVS:
        for label, top, bottom in RATIOS:
            per_round = [a[0] / b[0] for a, b in zip(rates[(env_id, top)], rates[(env_id, bottom)], strict=True)]
            per_round_cpu = [a[1] / b[1] for a, b in zip(rates[(env_id, top)], rates[(env_id, bottom)], strict=True)]
            median = statistics.median(per_round)
            ratio_rows.append(
                f"| {label} | `{env_id}` | {median:.2f} | {min(per_round):.2f} – {max(per_round):.2f} "
                f"| {statistics.median(per_round_cpu):.2f} |"
            )
            if env_id == "CartPole-v1" and top == "qlearning" and bottom == RAW:
                passed = "**PASS**" if median >= TARGET_RATIO else "**MISS**"
                verdict = (
                    f"Target: `QLearning.learn()` on `CartPole-v1` at >= {TARGET_RATIO:.0%} of the raw `env.step` rate "
                    f"of the same rounds: {median:.0%} (per round {min(per_round):.0%} – {max(per_round):.0%}) {passed}."
                )
    return "\n".join(
        [
            *report_head("Gymnasium envs through learn(): the fast path", "bench_gym_envs.py", command, quick),
            "",
            verdict,
            "",
            f"### Env steps per second (median of {rounds}, round-robin)",
            "",
            "| case | env | steps timed | median steps/s | min – max | µs/step | median steps per CPU-s |",
            "|---|---|---|---|---|---|---|",
            *rows,
            "",
            "### Ratios (per round: the two cases timed in the same round)",
            "",
            "| ratio | env | median of per-round ratios | min – max | median on CPU time |",
            "|---|---|---|---|---|",
            *ratio_rows,
            "",
            "### How measured",
            "",
            f"One process; every case first runs 500 steps untimed; then {rounds} rounds, the cases round-robin with "
            "the order rotated by one each round. Raw `env.step` is `gym.make(id)` (TimeLimit, OrderEnforcing, "
            "PassiveEnvChecker) stepped with precomputed `action_space.sample()` actions, resetting at episode ends. "
            f"Each `learn()` case builds a fresh model (seed {SEED}, {BINS} bins per dimension, the algorithm's "
            "defaults; CartPole's grid bounds ±4.8, ±3, ±0.42, ±3.5) and times only `learn(n)`, with "
            "`CallbackList([CheckpointCallback(save_freq=10**9), a counting callback])` on every step. ERTS-Q runs with "
            "its defaults (the paper's mountain-car settings, planner inline), under which its tree may not split within "
            "a timed budget on these envs: its figures are for a small tree. The fast path "
            "is what a `gym.make` env or a gymnasium id gets (`GymVecEnv`); the DummyVecEnv path is "
            "`make_dummy_vec_env` (`DummyVecEnv([DiscretizeObservation(Monitor(env))])`, what every gymnasium env got "
            "before). Steps/s are wall-clock (`time.perf_counter`); the CPU column (`time.process_time`) leaves out "
            "spells the process waited for a core on a shared machine.",
        ]
    )


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=7, help="timed rounds (default 7; the medians need >= 5)")
    parser.add_argument("--quick", action="store_true", help="smoke run: 1 round of small budgets, no report")
    parser.add_argument("--output", default=None, help="report file, or - for stdout (default: docs/benchmarks.md)")
    return parser.parse_args(argv)


def report_path(args: argparse.Namespace) -> Path | None:
    """Where the report goes: --output if given, else docs/benchmarks.md for a full run and nowhere for --quick."""
    if args.output is not None:
        return None if args.output == "-" else Path(args.output)
    return None if args.quick else ROOT / "docs" / "benchmarks.md"


def run_benchmark(
    argv: list[str] | None, write_report: Callable[..., str], section: str, envs: list[Any] = ENVS,
    learners: list[Any] = LEARNERS, bins: int | None = BINS, extra: ExtraCases | None = None,
) -> int:  # fmt: skip
    """Measure ``envs`` x ``learners`` as the command line says and write ``write_report``'s text to its section of
    docs/benchmarks.md (or where --output says)."""
    args = parse_args(argv)
    rounds = 1 if args.quick else args.rounds
    if rounds < 1:
        raise ValueError(f"--rounds must be >= 1, got {args.rounds}")
    rates, all_cases = measure(rounds, 0.01 if args.quick else 1.0, envs, learners, bins, extra)
    text = write_report(rates, all_cases, rounds, args.quick)
    target = report_path(args)
    if target is None:
        print(text)
    else:
        update_section(target, section, text, "Benchmarks")
    return 0


def main(argv: list[str] | None = None) -> int:
    # ERTS-Q's defaults are the paper's mountain-car settings: on these envs its tree may not split within a timed
    # budget, which it warns about; the speed is then that of a small tree (the report says so)
    warnings.filterwarnings("ignore", message=r".*the tree model has not split")
    return run_benchmark(argv, report, "gym-envs")


if __name__ == "__main__":
    raise SystemExit(main())
