"""``learn()`` against the all-numba limit: how much of each algorithm's time is Python's.

Step by step, ``learn()`` steps the env, enters the algorithm's compiled step and calls the callbacks once per VecEnv
step, in Python (``TabularAlgorithm._learn_step_by_step``, what a callback without a declared period gets); chunked,
it runs the steps up to the next episode end (or callback due) in one compiled call (:mod:`sb3_ertsq.common.chunks`).
The limit is one compiled loop over the same two kernels and the same arrays for the whole budget:
:func:`~sb3_ertsq.vec_env.native_kernels.step_copies` (the native env, Monitor's episode statistics and the
auto-reset, on workspaces cut up once and borrowed, as in ``learn_chunk``) then the step kernel, with no callback,
no info dicts, no episode bookkeeping in Python, no schedule refresh.

For each algorithm at the paper's settings on MazeEnv-v0 and MountainCarEnv-v0: three models from one seed, each
warmed up by ``learn(--warmup)`` (compiling everything), then timed over ``--steps`` more steps: ``learn()`` step by
step (a callback without a declared period), ``learn()`` chunked (no callback), and the compiled loop, ``--repeats``
times, interleaved; the report gives medians.

    python benchmarks/bench_learn_loop.py            # writes its section of docs/benchmarks.md (~3 min on 2 cores)
    python benchmarks/bench_learn_loop.py --quick    # brief, prints only
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path
from typing import Any

import numba as nb
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from sb3_ertsq.core.borrow import borrowed
from sb3_ertsq.experiment import ALGORITHMS, paper_hyperparams
from sb3_ertsq.experiment.provenance import git_commit, machine
from sb3_ertsq.experiment.report import update_section
from sb3_ertsq.representation.discretize import CELL_KEY, STATE_KEY
from sb3_ertsq.vec_env.native_kernels import step_copies, workspace_views

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUTPUT = ROOT / "docs" / "benchmarks.md"
ENVS = ("MazeEnv-v0", "MountainCarEnv-v0")


class EveryStep(BaseCallback):
    """A callback without a declared period: ``learn()`` calls it on every step (sb3_ertsq.callbacks.periods)."""

    def _on_step(self) -> bool:
        return True


@nb.njit(error_model="numpy")
def compiled_loop(kernel: Any, struct: Any, actions: Any, ints: Any, floats: Any, flags: Any, n_steps: int) -> tuple[int, int]:
    """``n_steps`` of (env step, algorithm step) in one compiled call: (steps taken, episodes ended); stops at a
    step the kernel refuses."""
    # the env's workspaces cut up once, borrowed, as learn_chunk does (sb3_ertsq.core.borrow)
    views = workspace_views(borrowed(ints), borrowed(floats))
    actions, flags = borrowed(actions), borrowed(flags)
    episodes = 0
    for step in range(n_steps):
        episodes += step_copies(actions, flags, ints[0], ints[1], views)
        if kernel(struct) != 0:
            return step + 1, episodes
    return n_steps, episodes


class Case:
    """One algorithm on one env: models timed through ``learn()`` step by step and chunked, and a twin timed through
    :func:`compiled_loop`."""

    def __init__(self, algo: str, env_id: str, warmup: int) -> None:
        self.algo, self.env_id = algo, env_id
        settings = paper_hyperparams(algo, env_id)
        self.stepper: Any = ALGORITHMS[algo](env_id, seed=0, **settings)
        self.stepper.learn(warmup, callback=EveryStep())
        self.learner: Any = ALGORITHMS[algo](env_id, seed=0, **settings)
        self.learner.learn(warmup)
        twin: Any = ALGORITHMS[algo](env_id, seed=0, **settings)
        twin.learn(warmup)
        source = twin._transition_source()
        state = np.array(twin._last_obs[STATE_KEY], dtype=np.float64).reshape(source.n_envs, source.n_dims)
        cell = np.array(twin._last_obs[CELL_KEY], dtype=np.int64).reshape(source.n_envs)
        # the ε-greedy actions the last step chose, as learn() goes on from them
        self.actions = np.array(twin._pending_actions[1], dtype=np.int64)
        self.struct = twin._bind_kernel(source, state, cell, self.actions).args[0]
        self.kernel = twin._step_kernel()
        self.arrays = (source._ints, source._floats, source._flags)
        self.twin = twin
        self.loop(1)  # compiles the loop for this kernel and struct

    def loop(self, n: int) -> tuple[int, int]:
        return compiled_loop(self.kernel, self.struct, self.actions, *self.arrays, n)

    def time_learn(self, n: int, step_by_step: bool = False) -> float:
        model = self.stepper if step_by_step else self.learner
        start = time.perf_counter()
        model.learn(n, reset_num_timesteps=False, log_interval=None, callback=EveryStep() if step_by_step else None)
        return n / (time.perf_counter() - start)

    def time_loop(self, n: int) -> float:
        start = time.perf_counter()
        taken, _ = self.loop(n)
        seconds = time.perf_counter() - start
        if taken != n:
            raise RuntimeError(f"{self.algo} on {self.env_id}: the compiled loop stopped at a refused step ({taken})")
        return n / seconds

    def close(self) -> None:
        self.stepper.close()
        self.learner.close()
        self.twin.close()


def measure(algos: list[str], envs: list[str], steps: int, warmup: int, repeats: int) -> list[dict[str, Any]]:
    cases = [Case(algo, env_id, warmup) for env_id in envs for algo in algos]
    steps_: dict[int, list[float]] = {k: [] for k in range(len(cases))}
    learn: dict[int, list[float]] = {k: [] for k in range(len(cases))}
    loop: dict[int, list[float]] = {k: [] for k in range(len(cases))}
    for _ in range(repeats):
        for k, case in enumerate(cases):
            steps_[k].append(case.time_learn(steps, step_by_step=True))
            learn[k].append(case.time_learn(steps))
            loop[k].append(case.time_loop(steps))
    rows = []
    for k, case in enumerate(cases):
        s, a, b = (statistics.median(v[k]) for v in (steps_, learn, loop))
        rows.append({"algo": case.algo, "env": case.env_id, "steps": s, "learn": a, "loop": b})
        case.close()
    return rows


def table(rows: list[dict[str, Any]]) -> str:
    lines = [
        "| algorithm | env | `learn()` step by step, steps/s | `learn()` chunked | chunked / step by step "
        "| all-numba loop | the loop / chunked |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        name = ALGORITHMS[row["algo"]].__name__
        lines.append(
            f"| `{name}` | {row['env']} | {row['steps']:,.0f} | {row['learn']:,.0f} | {row['learn'] / row['steps']:.1f}x "
            f"| {row['loop']:,.0f} | {row['loop'] / row['learn']:.2f}x |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algos", nargs="+", default=list(ALGORITHMS), choices=list(ALGORITHMS))
    parser.add_argument("--envs", nargs="+", default=list(ENVS), choices=list(ENVS))
    parser.add_argument("--steps", type=int, default=100_000, help="steps per timing")
    parser.add_argument("--warmup", type=int, default=5_000, help="steps learnt before timing (compiles everything)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--quick", action="store_true", help="2,000 steps, 1 repeat, QLearning and ERTSQ; printed only")
    parser.add_argument("--output", type=Path, default=DEFAULT_OUTPUT)
    args = parser.parse_args()
    if args.quick:
        args.steps, args.warmup, args.repeats, args.algos = 2_000, 500, 1, ["qlearning", "ertsq"]
    start = time.perf_counter()
    rows = measure(args.algos, args.envs, args.steps, args.warmup, args.repeats)
    body = table(rows)
    print(body)
    if args.quick:
        return
    info = machine()
    header = (
        "## learn() against the all-numba limit\n\n"
        f"Written by `python benchmarks/bench_learn_loop.py`, commit {git_commit()}, "
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {info['cpu']} ({info['usable_cores']} usable cores), "
        f"{(time.perf_counter() - start) / 60:.1f} min. Each algorithm at the paper's settings (inline planning), one "
        f"env copy, {args.steps:,} steps after {args.warmup:,} warm-up steps on each of three twin models: `learn()` "
        "step by step (a callback without a declared period, called on every step: the loop before chunked learning), "
        "`learn()` chunked (no callback, no logging: the steps up to each episode end in one compiled call), and one "
        "compiled loop over the same env step (`step_copies`: the native env with Monitor's statistics and the auto-reset, "
        "its workspaces borrowed as in chunked learning) "
        f"and the same step kernel for the whole budget; medians of {args.repeats} interleaved timings. The last column "
        "is what is left to Python in chunked learning (the episode ends' bookkeeping, the chunk calls), not learning."
    )
    update_section(args.output, "learn-loop", header + "\n\n" + body, "Benchmarks")


if __name__ == "__main__":
    main()
