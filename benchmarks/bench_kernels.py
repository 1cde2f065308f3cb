"""Per-call costs behind the kernel convention (``sb3_ertsq/core/structs.py``) and the tree's kernels.

- Entering a step kernel: every algorithm's compiled step, bound to its real arrays (one StructRef) by ``bind_kernel``
  (the exact signature's entry point), against the same call through numba's dispatcher (type dispatch per call).
- The tree model's kernels in an njit loop over recorded mountain-car transitions (40 x 40 grid, the paper's Table I
  thresholds), each taking the tree's StructRef: ``tree_insert`` against the same steps spelled out in the caller
  (``tree_add_sample``, ``tree_split_key``, ``tree_try_split``), lookup + prediction, and I_R's ``state_memory_record``.

Each case is timed ``--repeats`` times, the cases interleaved; the report gives medians in ns per call.

    python benchmarks/bench_kernels.py                 # writes its section of docs/benchmarks.md
    python benchmarks/bench_kernels.py --quick         # brief, prints only
"""

from __future__ import annotations

import argparse
import functools
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numba as nb
import numpy as np

from sb3_ertsq.core.rng import seed_state
from sb3_ertsq.experiment import ALGORITHMS, paper_hyperparams
from sb3_ertsq.experiment.provenance import git_commit, machine
from sb3_ertsq.experiment.report import update_section
from sb3_ertsq.models.state_memory import StateMemory, state_memory_record
from sb3_ertsq.models.tree.kernels import tree_lookup, tree_predict_leaf
from sb3_ertsq.models.tree.model import TreeModel
from sb3_ertsq.models.tree.samples import tree_add_sample
from sb3_ertsq.models.tree.split import tree_insert, tree_split_key, tree_try_split
from sb3_ertsq.representation.discretize import CELL_KEY, STATE_KEY
from sb3_ertsq.vec_env.native import MountainCarVecEnv

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUTPUT = ROOT / "docs" / "benchmarks.md"
ENV_ID = "MountainCarEnv-v0"


# ---------------------------------------------------------------------------------------------------- step kernels
def step_kernel_calls(algo: str, calls: int) -> dict[str, Callable[[], float]]:
    """Two ways to call ``algo``'s step kernel on its arrays; each timer returns ns per call."""
    model: Any = ALGORITHMS[algo](ENV_ID, seed=0, **paper_hyperparams(algo, ENV_ID))
    model.learn(2000)
    source = model._transition_source()
    state = np.array(model._last_obs[STATE_KEY], dtype=np.float64).reshape(source.n_envs, source.n_dims)
    cell = np.array(model._last_obs[CELL_KEY], dtype=np.int64).reshape(source.n_envs)
    actions = np.zeros(source.n_envs, dtype=np.int64)
    source.step_transitions(actions)
    entry = model._bind_kernel(source, state, cell, actions)
    dispatched = functools.partial(model._step_kernel(), entry.args[0])

    def timer(call: Callable[[], int]) -> Callable[[], float]:
        def run() -> float:
            start = time.perf_counter()
            for _ in range(calls):
                call()
            return (time.perf_counter() - start) / calls * 1e9

        return run

    return {"bind_kernel (entry point)": timer(entry), "numba dispatcher": timer(dispatched)}


# ---------------------------------------------------------------------------------------------------- tree kernels
def recorded_transitions(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``n`` real mountain-car transitions under random actions: states, actions, next states, rewards, terminals."""
    venv = MountainCarVecEnv(n_envs=1, seed=0)
    venv.reset()
    rng = np.random.default_rng(0)
    states, next_states = np.zeros((n, 2)), np.zeros((n, 2))
    actions = rng.integers(3, size=n).astype(np.int64)
    rewards, terminals = np.zeros(n), np.zeros(n, dtype=np.bool_)
    for k in range(n):
        states[k] = venv.reset_state[0]
        venv.step_transitions(actions[k : k + 1])
        next_states[k], rewards[k], terminals[k] = venv.next_state[0], venv.rewards[0], venv.terminated[0]
    return states, actions, next_states, rewards, terminals


@nb.njit(error_model="numpy")
def _insert_loop(tree: Any, states: Any, actions: Any, next_states: Any, rewards: Any, terminals: Any) -> int:
    splits = 0
    for k in range(states.shape[0]):
        splits += tree_insert(tree, states[k], actions[k], next_states[k], rewards[k], terminals[k])
    return splits


@nb.njit(error_model="numpy")
def _spelled_out_loop(tree: Any, states: Any, actions: Any, next_states: Any, rewards: Any, terminals: Any) -> int:
    splits = 0
    for k in range(states.shape[0]):
        leaf = tree_add_sample(tree, states[k], actions[k], next_states[k], rewards[k], terminals[k])
        if tree_split_key(tree.leaf_stats, tree.params, leaf, actions[k]) >= 0:
            splits += tree_try_split(tree, leaf, actions[k])
    return splits


@nb.njit(error_model="numpy")
def _predict_loop(tree: Any, states: Any, actions: Any, mu: Any) -> float:
    total = 0.0
    for k in range(states.shape[0]):
        leaf = tree_lookup(tree, states[k])
        known, reward, _ = tree_predict_leaf(tree, leaf, actions[k], mu)
        total += reward if known else 0.0
    return total


@nb.njit(error_model="numpy")
def _record_loop(memory: Any, states: Any, rng: Any) -> int:
    total = 0
    for k in range(states.shape[0]):
        total += state_memory_record(memory, states[k], rng)
    return total


def tree_kernel_timers(n: int) -> dict[str, Callable[[], float]]:
    """ns per call of the tree's kernels, each on a fresh model fed the same ``n`` transitions."""
    states, actions, next_states, rewards, terminals = recorded_transitions(n)
    model: Any = ALGORITHMS["ertsq"](ENV_ID, seed=0, **paper_hyperparams("ertsq", ENV_ID))
    config = model.tree_model.config

    def fresh() -> Any:
        return TreeModel(**config).struct()

    def timed(loop: Callable[..., Any], *args: Any) -> float:
        start = time.perf_counter()
        loop(*args)
        return (time.perf_counter() - start) / n * 1e9

    grown = fresh()
    _insert_loop(grown, states, actions, next_states, rewards, terminals)
    return {
        "tree_insert": lambda: timed(_insert_loop, fresh(), states, actions, next_states, rewards, terminals),
        "tree_add_sample + tree_split_key (+ tree_try_split)": lambda: timed(
            _spelled_out_loop, fresh(), states, actions, next_states, rewards, terminals
        ),
        "tree_lookup + tree_predict_leaf (grown tree)": lambda: timed(_predict_loop, grown, states, actions, np.zeros(2)),
        "state_memory_record": lambda: timed(_record_loop, StateMemory(2, 100_000).struct(), states, seed_state(0)),
    }


# ---------------------------------------------------------------------------------------------------- running
def run(timers: dict[str, Callable[[], float]], repeats: int) -> dict[str, list[float]]:
    for timer in timers.values():
        timer()
    results: dict[str, list[float]] = {name: [] for name in timers}
    for _ in range(repeats):
        for name, timer in timers.items():
            results[name].append(timer())
    return results


def markdown(step: dict[str, dict[str, list[float]]], tree: dict[str, list[float]], command: str, repeats: int) -> str:
    info = machine()
    lines = [
        "## Kernel calls: ns per call",
        "",
        f"Written by `benchmarks/bench_kernels.py` (`{command}`), commit {git_commit()}, {info['date']}, {info['cpu']}. "
        f"Median [min - max] of {repeats} interleaved repetitions.",
        "",
        "### Entering the step kernel (its real arrays, one StructRef)",
        "",
        "| algorithm | `bind_kernel` (entry point) | numba dispatcher | saved per step |",
        "|---|---|---|---|",
    ]
    for algo, times in step.items():
        entry, dispatched = (statistics.median(times[key]) for key in ("bind_kernel (entry point)", "numba dispatcher"))
        lines.append(f"| `{ALGORITHMS[algo].__name__}` | {entry:,.0f} | {dispatched:,.0f} | {dispatched - entry:,.0f} |")
    lines += [
        "",
        "Both columns include the step's own work (one eq. 3 update and the model's share; the env is not stepped).",
        "",
        "### The tree model's kernels, called from an njit loop",
        "",
        "| kernel | ns per call |",
        "|---|---|",
    ]
    for name, per_call in tree.items():
        lines.append(f"| `{name}` | {statistics.median(per_call):,.0f} [{min(per_call):,.0f} - {max(per_call):,.0f}] |")
    lines += [
        "",
        "Mountain-car transitions under random actions, the paper's Table I thresholds on the 40 x 40 grid, a fresh tree "
        "per repetition (so splits are included where they happen); lookup and prediction on the grown tree.",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--quick", action="store_true", help="brief runs; writes nothing unless --output")
    parser.add_argument("--output", type=Path, default=None, help="the page to write the section to")
    args = parser.parse_args(argv)
    calls, n, repeats = (2000, 2000, 1) if args.quick else (200_000, 100_000, args.repeats)
    step = {algo: run(step_kernel_calls(algo, calls), repeats) for algo in ALGORITHMS}
    tree = run(tree_kernel_timers(n), repeats)
    text = markdown(step, tree, " ".join(["python benchmarks/bench_kernels.py", *(argv or sys.argv[1:])]), repeats)
    print(text)
    output = args.output if args.output is not None else (None if args.quick else DEFAULT_OUTPUT)
    if output is not None:
        update_section(output, "kernels", text, title="Benchmarks")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
