"""Speed benchmark: env steps per second of every learner, of the env stepping paths, and of the references.

Everything is measured in one run, side by side: each case is timed ``--repeats`` times, the cases interleaved
round-robin (the order rotated each round), and the report gives medians, min-max, and ratios of medians. Cases:

- ``learn()`` of every tabular algorithm on ``MountainCarEnv-v0`` and ``MazeEnv-v0`` (the env id: the native
  VecEnv), the paper's settings from ``sb3_ertsq/hyperparams/*.yml``, with a real SB3 callback list: chunked (a
  callback with a declared period, sb3_ertsq.callbacks.periods: many steps per compiled call) and step by step (a
  callback called on every step, as before chunked learning), side by side;
  ``QLearning`` also through a ``gym.make`` env (the ``DummyVecEnv`` path); ``ERQLearning`` and ``DynaQ`` at
  N = 5 and N = 15; ``TreeDynaQ``, ``ERTSQ`` and ``PrioritizedERTSQ`` from a fresh model (their speed depends on the
  tree's size);
- raw env stepping: the native VecEnv's ``step_transitions`` loop, its public ``step()``, ``gym.make(id).step()``;
- SB3's ``DQN.learn()`` with rl-zoo3's ``MountainCar-v0`` hyperparameters, torch on 1 thread;
- a plain Python/numpy tabular Q-learning loop over ``gym.make("MountainCarEnv-v0")`` (the speed a direct
  implementation gets).

Usage::

    python benchmarks/bench_speed.py                     # full run (a few minutes), writes docs/benchmarks.md
    python benchmarks/bench_speed.py --quick             # every case briefly: a smoke test, writes nothing
    python benchmarks/bench_speed.py --quick --output /tmp/bench.md
"""

from __future__ import annotations

import argparse
import datetime
import functools
import gc
import itertools
import os
import platform
import shlex
import statistics
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numba
import numpy as np
import stable_baselines3
import torch
from stable_baselines3 import DQN
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback

import sb3_ertsq
from sb3_ertsq.callbacks.periods import NEVER
from sb3_ertsq.experiment import paper_hyperparams
from sb3_ertsq.experiment.baselines import RL_ZOO3_DQN
from sb3_ertsq.experiment.provenance import cpu_name, git_commit
from sb3_ertsq.experiment.report import update_section
from sb3_ertsq.vec_env.env_util import make_dummy_vec_env
from sb3_ertsq.vec_env.native import NATIVE_VEC_ENVS

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUTPUT = ROOT / "docs" / "benchmarks.md"
PAGE_TITLE = "Benchmarks"
MOUNTAIN_CAR, MAZE = "MountainCarEnv-v0", "MazeEnv-v0"
ENVS = (MOUNTAIN_CAR, MAZE)
SEED = 0
# Steps of the untimed warm-up learn() (numba compiles, or loads its cache, on first use).
WARMUP_STEPS = 3_000
DEFAULT_REPEATS = 7
# The quick smoke mode's defaults: every case briefly, once.
QUICK_SCALE = 0.02
QUICK_REPEATS = 1

# rl-baselines3-zoo's MountainCar-v0 DQN (n_timesteps 1.2e5 there; we time a slice of it).
ZOO_DQN_MOUNTAIN_CAR: dict[str, Any] = {"policy": "MlpPolicy", **RL_ZOO3_DQN["MountainCar-v0"]}


# ---------------------------------------------------------------------------------------------------- helpers
class StepCounter(BaseCallback):
    """A trivial callback: counts its calls (the benchmark checks that it ran on every step)."""

    def __init__(self) -> None:
        super().__init__()
        self.count = 0

    def _on_step(self) -> bool:
        self.count += 1
        return True


class DeclaredCounter(StepCounter):
    """:class:`StepCounter` with a declared period (sb3_ertsq.callbacks.periods): no call matters, episode ends
    included, so ``learn()`` runs in chunks; its ``n_calls`` still counts every step (the benchmark checks it)."""

    def calls_until_due(self) -> int:
        return NEVER

    def needs_episode_ends(self) -> bool:
        return False

    def _on_step(self) -> bool:
        self.count = self.n_calls
        return True


def callbacks(workdir: Path, chunked: bool = False) -> tuple[CallbackList, StepCounter]:
    """The callback list every timed ``learn()`` runs with: SB3's CheckpointCallback (never due) and a counter, one
    called on every step, or one with a declared period (``chunked``: the steps between episode ends in chunks)."""
    counter = DeclaredCounter() if chunked else StepCounter()
    return CallbackList([CheckpointCallback(save_freq=10**9, save_path=str(workdir)), counter]), counter


def action_pool(n_actions: int, shape: tuple[int, ...] | None, size: int = 4096) -> list[Any]:
    """``size`` random valid actions, drawn in advance: int64 arrays of ``shape``, or Python ints when None."""
    rng = np.random.default_rng(SEED)
    if shape is None:
        return [int(a) for a in rng.integers(n_actions, size=size)]
    return list(rng.integers(n_actions, size=(size, *shape), dtype=np.int64))


# (wall-clock seconds, CPU seconds of this process)
Timing = tuple[float, float]


class Stopwatch:
    """Wall-clock and process CPU time since creation: CPU time leaves out the spells the process waited for a core."""

    def __init__(self) -> None:
        self._wall, self._cpu = time.perf_counter(), time.process_time()

    def elapsed(self) -> Timing:
        return time.perf_counter() - self._wall, time.process_time() - self._cpu


def timed_loop(step: Callable[[Any], Any], actions: list[Any], n_steps: int) -> Timing:
    """The time to call ``step`` on ``n_steps`` actions cycled from ``actions`` (the loop itself is C-level)."""
    feed = itertools.islice(itertools.cycle(actions), n_steps)
    watch = Stopwatch()
    for action in feed:
        step(action)
    return watch.elapsed()


# ---------------------------------------------------------------------------------------------------- cases
@dataclass
class Case:
    """One measured thing: ``run(n)`` times n env steps and returns (timing, extra figures such as tree leaves).

    ``key`` names the case in targets and ratios (with the env id); ``label`` is its row in the report.
    """

    key: str
    label: str
    env_id: str
    group: str
    steps: int
    prepare: Callable[[], Any]
    run: Callable[[int], tuple[Timing, dict[str, float]]]
    note: str = ""
    timings: list[Timing] = field(default_factory=list)
    extras: list[dict[str, float]] = field(default_factory=list)

    @property
    def rates(self) -> list[float]:
        """Env steps per wall-clock second, one per repetition."""
        return [self.steps / wall for wall, _ in self.timings]

    @property
    def cpu_rates(self) -> list[float]:
        """Env steps per CPU second of the process, one per repetition."""
        return [self.steps / max(cpu, 1e-9) for _, cpu in self.timings]

    @property
    def median(self) -> float:
        return statistics.median(self.rates) if self.timings else float("nan")

    @property
    def cpu_median(self) -> float:
        return statistics.median(self.cpu_rates) if self.timings else float("nan")


def learn_case(
    algo: str,
    env_id: str,
    steps: int,
    workdir: Path,
    *,
    key: str,
    label: str,
    native: bool = True,
    chunked: bool = False,
    note: str = "",
    **overrides: Any,
) -> Case:
    """``<Algo>.learn(steps)`` from a fresh model (seed 0), with the callback list on every step, or ``chunked``: with
    a declared period (sb3_ertsq.callbacks.periods), so that ``learn()`` runs the steps between episode ends in
    compiled chunks."""
    cls = getattr(sb3_ertsq, algo)
    params = paper_hyperparams(algo.lower(), env_id, overrides)

    def build() -> Any:
        return cls(env_id if native else make_dummy_vec_env(env_id, params.get("bins")), seed=SEED, **params)

    def prepare() -> None:
        # A throwaway model: compiles (or loads) every kernel the timed runs use.
        model = build()
        model.learn(WARMUP_STEPS, callback=callbacks(workdir, chunked)[0])
        model.env.close()

    def run(n_steps: int) -> tuple[Timing, dict[str, float]]:
        model = build()
        callback, counter = callbacks(workdir, chunked)
        watch = Stopwatch()
        model.learn(n_steps, callback=callback)
        elapsed = watch.elapsed()
        if chunked:
            counter.count = counter.n_calls
        if counter.count != n_steps or model.num_timesteps != n_steps:
            raise RuntimeError(f"{label} on {env_id}: {counter.count} callback calls for {n_steps} steps")
        extra: dict[str, float] = {}
        tree = getattr(model, "tree_model", None)
        if tree is not None:
            extra["leaves"] = float(tree.n_leaves)
        model.env.close()
        return elapsed, extra

    return Case(key, label, env_id, "learn", steps, prepare, run, note)


def discrete_size(space: Any) -> int:
    """The number of actions of a Discrete space (SB3 types a VecEnv's action space as any Space)."""
    return int(space.n)


def step_transitions_case(env_id: str, steps: int) -> Case:
    """The native VecEnv's fast path as the learning loop calls it: ``step_transitions(actions)`` per step."""

    def run(n_steps: int) -> tuple[Timing, dict[str, float]]:
        venv = NATIVE_VEC_ENVS[env_id](n_envs=1, seed=SEED)
        venv.reset()
        elapsed = timed_loop(venv.step_transitions, action_pool(discrete_size(venv.action_space), (1,)), n_steps)
        venv.close()
        return elapsed, {}

    return Case(
        "step_transitions", "native VecEnv `step_transitions()`", env_id, "env", steps, functools.partial(run, 1000), run
    )


def vec_step_case(env_id: str, steps: int) -> Case:
    """The native VecEnv's public SB3 ``step(actions)``: validation, observation dict copies, infos."""

    def run(n_steps: int) -> tuple[Timing, dict[str, float]]:
        venv = NATIVE_VEC_ENVS[env_id](n_envs=1, seed=SEED)
        venv.reset()
        elapsed = timed_loop(venv.step, action_pool(discrete_size(venv.action_space), (1,)), n_steps)
        venv.close()
        return elapsed, {}

    return Case("vec_step", "native VecEnv `step()`", env_id, "env", steps, functools.partial(run, 1000), run)


def gym_step_case(env_id: str, steps: int) -> Case:
    """``gym.make(id).step(a)`` on a single env (TimeLimit, OrderEnforcing, PassiveEnvChecker), resetting at episode ends."""

    def run(n_steps: int) -> tuple[Timing, dict[str, float]]:
        env = gym.make(env_id)
        env.reset(seed=SEED)
        env_step, env_reset = env.step, env.reset

        def step(action: int) -> None:
            _, _, terminated, truncated, _ = env_step(action)
            if terminated or truncated:
                env_reset()

        elapsed = timed_loop(step, action_pool(int(env.action_space.n), None), n_steps)  # type: ignore[attr-defined]
        env.close()
        return elapsed, {}

    return Case("gym_step", "`gym.make(id).step()`", env_id, "env", steps, functools.partial(run, 1000), run)


def python_q_learning(n_steps: int, env_id: str = MOUNTAIN_CAR) -> Timing:
    """REFERENCE, not the package: a straightforward per-step Python/numpy tabular Q-learning loop over ``gym.make``.

    Same settings as ``QLearning`` (qlearning.yml: β, γ, ε, the 40 x 40 grid, random tie-breaking); returns the
    time the ``n_steps`` took.
    """
    params = paper_hyperparams("qlearning", env_id)
    β, γ, ε = params["learning_rate"], params["gamma"], params["exploration_rate"]
    env = gym.make(env_id)
    space = env.observation_space
    bins = np.asarray(params["bins"], dtype=np.int64)
    low, scale = space.low, bins / (space.high - space.low)  # type: ignore[attr-defined]
    strides = np.cumprod([1, *bins[:0:-1]])[::-1]
    n_actions = int(env.action_space.n)  # type: ignore[attr-defined]
    q = np.zeros((int(np.prod(bins)), n_actions))
    rng = np.random.default_rng(SEED)

    def discretize(obs: np.ndarray) -> int:
        return int(np.clip(((obs - low) * scale).astype(np.int64), 0, bins - 1) @ strides)

    watch = Stopwatch()
    obs, _ = env.reset(seed=SEED)
    s = discretize(obs)
    for _ in range(n_steps):
        # ε-greedy, ties broken at random
        if rng.random() < ε:
            a = int(rng.integers(n_actions))
        else:
            row = q[s]
            a = int(rng.choice(np.flatnonzero(row == row.max())))
        obs, r, terminated, truncated, _ = env.step(a)
        s_next = discretize(obs)
        # eq. 3
        target = r if terminated else r + γ * q[s_next].max()
        q[s, a] += β * (target - q[s, a])
        if terminated or truncated:
            obs, _ = env.reset()
            s_next = discretize(obs)
        s = s_next
    elapsed = watch.elapsed()
    env.close()
    return elapsed


def python_reference_case(steps: int) -> Case:
    return Case(
        "python",
        "REFERENCE: plain Python/numpy Q-learning loop",
        MOUNTAIN_CAR,
        "reference",
        steps,
        functools.partial(python_q_learning, 500),
        lambda n: (python_q_learning(n), {}),
        "over `gym.make`, not the package",
    )


def dqn_case(steps: int, workdir: Path) -> Case:
    """SB3 ``DQN.learn()`` with rl-zoo3's MountainCar-v0 hyperparameters: timed for ``steps`` after ``learning_starts``."""
    learning_starts = int(ZOO_DQN_MOUNTAIN_CAR["learning_starts"])
    # DQN collects train_freq steps at a time: a multiple of it is what learn(steps) really runs.
    train_freq = int(ZOO_DQN_MOUNTAIN_CAR["train_freq"])
    steps = -(-steps // train_freq) * train_freq

    def build() -> DQN:
        torch.set_num_threads(1)
        model = DQN(env=gym.make(MOUNTAIN_CAR), seed=SEED, device="cpu", **ZOO_DQN_MOUNTAIN_CAR)
        # Untimed: the random-action phase that fills the buffer before the first gradient step.
        model.learn(learning_starts)
        return model

    def prepare() -> None:
        build().learn(200, reset_num_timesteps=False)

    def run(n_steps: int) -> tuple[Timing, dict[str, float]]:
        model = build()
        callback, counter = callbacks(workdir)
        watch = Stopwatch()
        model.learn(n_steps, callback=callback, reset_num_timesteps=False)
        elapsed = watch.elapsed()
        if counter.count != n_steps:
            raise RuntimeError(f"DQN: {counter.count} callback calls for {n_steps} steps")
        return elapsed, {}

    return Case(
        "DQN",
        "SB3 `DQN.learn()`, rl-zoo3 MountainCar-v0 hyperparameters",
        MOUNTAIN_CAR,
        "reference",
        steps,
        prepare,
        run,
        f"`torch.set_num_threads(1)`; timed after learning_starts={learning_starts}",
    )


def make_cases(scale: float, workdir: Path) -> list[Case]:
    """Every case of the benchmark; ``scale`` multiplies the timed steps (cheap: nothing is built here)."""

    def n(base: int, minimum: int = 500) -> int:
        return max(minimum, int(base * scale))

    cases: list[Case] = []

    def both(algo: str, env_id: str, steps: int, key: str, label: str, **kwargs: Any) -> None:
        # chunked learning (the default where callbacks allow it), then the step-by-step loop of before it
        cases.append(learn_case(algo, env_id, steps, workdir, key=key, label=label, chunked=True, **kwargs))
        label_steps = f"{label}, step by step"
        cases.append(learn_case(algo, env_id, steps, workdir, key=f"{key}-steps", label=label_steps, **kwargs))

    for env_id in ENVS:
        both("QLearning", env_id, n(1_000_000), "QLearning", "`QLearning.learn()`, native VecEnv")
    for env_id in ENVS:
        label = "`QLearning.learn()`, `gym.make` env (DummyVecEnv)"
        cases.append(learn_case("QLearning", env_id, n(50_000), workdir, key="QLearning-dummy", label=label, native=False))
    for algo in ("ERQLearning", "DynaQ"):
        for planning_steps in (5, 15):
            for env_id in ENVS:
                key, label = f"{algo}-N{planning_steps}", f"`{algo}.learn()` N={planning_steps}"
                both(algo, env_id, n(300_000), key, label, planning_steps=planning_steps)
    for algo in ("TreeDynaQ", "ERTSQ", "PrioritizedERTSQ"):
        for env_id in ENVS:
            t = paper_hyperparams(algo.lower(), env_id)["planning_steps"]
            note = "fresh model, YAML settings; leaves at the end"
            both(algo, env_id, n(200_000), algo, f"`{algo}.learn()` T={t}", note=note)
    for env_id in ENVS:
        cases.append(step_transitions_case(env_id, n(1_000_000)))
    for env_id in ENVS:
        cases.append(vec_step_case(env_id, n(200_000)))
    for env_id in ENVS:
        cases.append(gym_step_case(env_id, n(200_000)))
    cases.append(dqn_case(n(5_000, minimum=200), workdir))
    cases.append(python_reference_case(n(30_000)))
    return cases


# ---------------------------------------------------------------------------------------------------- targets, ratios
@dataclass(frozen=True)
class Target:
    """A speed floor (env steps/s) for the median of one case."""

    key: str
    env_id: str
    floor: float


TARGETS = (
    # issue 27's goal for chunked learning: 4M steps/s
    Target("QLearning", MOUNTAIN_CAR, 4_000_000),
    Target("QLearning", MAZE, 4_000_000),
    Target("QLearning-steps", MOUNTAIN_CAR, 300_000),
    Target("ERQLearning-N5", MOUNTAIN_CAR, 200_000),
    Target("DynaQ-N5", MOUNTAIN_CAR, 200_000),
    Target("ERTSQ", MAZE, 150_000),
    Target("PrioritizedERTSQ", MAZE, 100_000),
    Target("PrioritizedERTSQ", MOUNTAIN_CAR, 100_000),
)

# (what, numerator (key, env), denominator (key, env))
RATIOS: tuple[tuple[str, tuple[str, str], tuple[str, str]], ...] = (
    *(
        (f"{key}: chunked / step by step", (key, env_id), (f"{key}-steps", env_id))
        for key in ("QLearning", "ERQLearning-N5", "DynaQ-N5", "TreeDynaQ", "ERTSQ", "PrioritizedERTSQ")
        for env_id in ENVS
    ),
    ("QLearning / DQN", ("QLearning", MOUNTAIN_CAR), ("DQN", MOUNTAIN_CAR)),
    ("QLearning step by step / DQN", ("QLearning-steps", MOUNTAIN_CAR), ("DQN", MOUNTAIN_CAR)),
    ("QLearning / plain Python/numpy Q-learning", ("QLearning", MOUNTAIN_CAR), ("python", MOUNTAIN_CAR)),
    ("QLearning, native VecEnv / DummyVecEnv", ("QLearning", MOUNTAIN_CAR), ("QLearning-dummy", MOUNTAIN_CAR)),
    ("QLearning, native VecEnv / DummyVecEnv", ("QLearning", MAZE), ("QLearning-dummy", MAZE)),
    ("`step_transitions()` / `gym.make` step", ("step_transitions", MOUNTAIN_CAR), ("gym_step", MOUNTAIN_CAR)),
    ("`step_transitions()` / `gym.make` step", ("step_transitions", MAZE), ("gym_step", MAZE)),
    ("QLearning.learn() / `step_transitions()`", ("QLearning", MOUNTAIN_CAR), ("step_transitions", MOUNTAIN_CAR)),
    ("DynaQ N=5 / QLearning", ("DynaQ-N5", MOUNTAIN_CAR), ("QLearning", MOUNTAIN_CAR)),
    ("ERTSQ T=15 / QLearning", ("ERTSQ", MAZE), ("QLearning", MAZE)),
    ("PrioritizedERTSQ / ERTSQ", ("PrioritizedERTSQ", MAZE), ("ERTSQ", MAZE)),
    ("PrioritizedERTSQ / ERTSQ", ("PrioritizedERTSQ", MOUNTAIN_CAR), ("ERTSQ", MOUNTAIN_CAR)),
)


def find(cases: Sequence[Case], key: str, env_id: str) -> Case | None:
    """The case named ``key`` on ``env_id``, if it ran."""
    for case in cases:
        if case.key == key and case.env_id == env_id and case.timings:
            return case
    return None


def ratio_rows(cases: Sequence[Case]) -> list[tuple[str, str, float, float, float]]:
    """(what, env, ratio of medians, min and max of the per-round ratios) for every ratio whose cases ran."""
    rows = []
    for what, top_key, bottom_key in RATIOS:
        top, bottom = find(cases, *top_key), find(cases, *bottom_key)
        if top is None or bottom is None:
            continue
        paired = [a / b for a, b in zip(top.rates, bottom.rates, strict=True)]
        env = top.env_id if top.env_id == bottom.env_id else f"{top.env_id} / {bottom.env_id}"
        rows.append((what, env, top.median / bottom.median, min(paired), max(paired)))
    return rows


# ---------------------------------------------------------------------------------------------------- running
def run_benchmark(cases: Sequence[Case], repeats: int, log: Callable[[str], None]) -> None:
    """Warm every case up, then time each ``repeats`` times, round-robin, the order rotated by one each round."""
    for case in cases:
        log(f"warm-up: {case.label} / {case.env_id}")
        case.prepare()
    for round_index in range(repeats):
        shift = round_index % len(cases)
        for case in [*cases[shift:], *cases[:shift]]:
            gc.collect()
            timing, extra = case.run(case.steps)
            case.timings.append(timing)
            case.extras.append(extra)
            wall, cpu = timing
            log(
                f"round {round_index + 1}/{repeats}: {case.label} / {case.env_id}: "
                f"{case.steps / wall:,.0f} steps/s ({case.steps / max(cpu, 1e-9):,.0f} per CPU-s)"
            )


def machine_info(cases: Sequence[Case], load_before: float, commit: str) -> dict[str, str]:
    """The machine, the versions, and how much of a core the timed sections got (a shared machine shows here)."""
    cpu = cpu_name()
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {
        "CPU": cpu,
        "cores": f"{os.cpu_count()} logical, {usable} usable by this process",
        "OS": platform.platform(),
        "Python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "torch": f"{torch.__version__} ({torch.get_num_threads()} thread)",
        "stable-baselines3": stable_baselines3.__version__,
        "gymnasium": gym.__version__,
        "sb3_ertsq": f"{sb3_ertsq.__version__} (commit {commit} when the run started)",
        "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "load average (1 min), before / after": f"{load_before:.2f} / {_load():.2f}",
        "CPU share of the timed sections": _share_text(cpu_share(cases)),
    }


def _share_text(share: float) -> str:
    if share >= 0.95:
        return f"{share:.0%} (the process had its core)"
    return f"{share:.0%}: other work competed for the cores; compare the steps-per-CPU-second column"


def _load() -> float:
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")


def cpu_share(cases: Sequence[Case]) -> float:
    """Process CPU time over wall-clock time, summed over every timed repetition."""
    wall = sum(w for case in cases for w, _ in case.timings)
    cpu = sum(c for case in cases for _, c in case.timings)
    return cpu / wall if wall > 0 else float("nan")


# ---------------------------------------------------------------------------------------------------- reporting
def _fmt(rate: float) -> str:
    return f"{rate:,.0f}"


def _leaves(case: Case) -> str:
    leaves = [extra["leaves"] for extra in case.extras if "leaves" in extra]
    if not leaves:
        return ""
    low, high = min(leaves), max(leaves)
    return f"{low:.0f} leaves" if low == high else f"{low:.0f}-{high:.0f} leaves"


def result_rows(cases: Sequence[Case]) -> list[list[str]]:
    rows = []
    for case in cases:
        rates = case.rates
        notes = "; ".join(part for part in (_leaves(case), case.note) if part)
        rows.append(
            [
                case.label,
                f"`{case.env_id}`",
                case.group,
                f"{case.steps:,}",
                _fmt(case.median),
                f"{_fmt(min(rates))} – {_fmt(max(rates))}",
                f"{1e6 / case.median:.2f}",
                _fmt(case.cpu_median),
                notes,
            ]
        )
    return rows


RESULT_HEADER = [
    "case",
    "env",
    "group",
    "steps timed",
    "median steps/s",
    "min – max",
    "µs/step",
    "median steps per CPU-s",
    "notes",
]


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return lines


def target_rows(cases: Sequence[Case]) -> list[list[str]]:
    rows = []
    for target in TARGETS:
        case = find(cases, target.key, target.env_id)
        if case is None:
            rows.append([target.key, f"`{target.env_id}`", f"≥ {_fmt(target.floor)}", "not run", "—", "—", "—"])
            continue
        verdict = "PASS" if case.median >= target.floor else "MISS"
        cpu_verdict = "PASS" if case.cpu_median >= target.floor else "MISS"
        floor = f"≥ {_fmt(target.floor)}"
        rows.append(
            [case.label, f"`{target.env_id}`", floor, _fmt(case.median), f"**{verdict}**", _fmt(case.cpu_median), cpu_verdict]
        )
    return rows


def write_markdown(path: Path, cases: Sequence[Case], args: argparse.Namespace, command: str, info: dict[str, str]) -> None:
    lines = [
        "## Speed: env steps per second",
        "",
        "Written by `benchmarks/bench_speed.py`; do not edit by hand, rerun it. Command:",
        "",
        "```bash",
        command,
        "```",
        "",
    ]
    if args.quick:
        lines += ["> **Quick smoke run**: every case ran briefly; the numbers below are not meaningful.", ""]
    lines += ["### Machine", "", *markdown_table(["", ""], [[key, value] for key, value in info.items()]), ""]
    lines += [
        f"### Env steps per second (median of {args.repeats}, round-robin)",
        "",
        *markdown_table(RESULT_HEADER, result_rows(cases)),
        "",
        "### Ratios",
        "",
        "The ratio of the medians, and the range of the per-round ratios (the two cases timed in the same round).",
        "",
        *markdown_table(
            ["ratio", "env", "of medians", "per-round min – max"],
            [[what, env, f"{r:,.1f}×", f"{lo:,.1f}× – {hi:,.1f}×"] for what, env, r, lo, hi in ratio_rows(cases)],
        ),
        "",
        "### Targets",
        "",
        *markdown_table(
            ["case", "env", "target steps/s", "median steps/s", "verdict", "median per CPU-s", "on CPU time"],
            target_rows(cases),
        ),
        "",
        "### How measured",
        "",
        "One process runs every case. Each case is first warmed up untimed (a throwaway `learn()` of "
        f"{WARMUP_STEPS:,} steps, so numba has compiled or loaded every kernel; torch has run DQN's network once), then "
        f"timed {args.repeats} times, the cases interleaved round-robin with the order rotated by one each round, so "
        "that a slow spell of the machine hits every case alike; the table gives the median and the range. Each "
        "`learn()` repetition builds a fresh model (seed 0, settings from `sb3_ertsq/hyperparams/<algo>.yml`; the tree "
        "methods' speed depends on the tree's size, so they always start from an empty tree) and times only the "
        "`learn(n)` call, with `CallbackList([CheckpointCallback(save_freq=10**9), a counting BaseCallback])`: a plain "
        "counter, called on every step (rows marked *step by step*: the loop before chunked learning, still what a "
        "callback without a declared period gets), or one that declares that no call matters (episode ends included), "
        "so that `learn()` runs in compiled chunks (the other rows; the benchmark checks that the counter's `n_calls` "
        "is n). An env id selects the native VecEnv; a `gym.make` env "
        "goes through SB3's `DummyVecEnv` with `Monitor`. Env stepping feeds precomputed random valid actions; "
        "`gym.make` stepping resets at episode ends. DQN (`torch.set_num_threads(1)`) is timed after its "
        "`learning_starts` random steps, over steps that each cost a share of `gradient_steps=8` updates every "
        "`train_freq=16` steps. The plain Python/numpy Q-learning loop is a reference written in the benchmark file, "
        "not the package. Steps/s are wall-clock (`time.perf_counter`), and targets are judged on them; the "
        "steps-per-CPU-second column (`time.process_time`) leaves out the spells the process waited for a core, so "
        "where it is much higher than the wall-clock figure the machine was busy with other work during the run. "
        "Compare ratios within one run rather than numbers across runs.",
        "",
    ]
    update_section(path, "speed", "\n".join(lines), title=PAGE_TITLE)


def print_table(cases: Sequence[Case]) -> None:
    header = ["case", "env", "median steps/s", "min – max", "per CPU-s", "notes"]
    rows = [[r[0].replace("`", ""), r[1].replace("`", ""), r[4], r[5], r[7], r[8]] for r in result_rows(cases)]
    widths = [max(len(str(x)) for x in column) for column in zip(header, *rows, strict=False)]
    for row in [header, ["-" * w for w in widths], *rows]:
        print("  ".join(str(x).ljust(w) for x, w in zip(row, widths, strict=False)).rstrip())
    print()
    for what, env, r, lo, hi in ratio_rows(cases):
        print(f"{what.replace('`', '')} ({env}): {r:,.1f}x  (per round {lo:,.1f}x - {hi:,.1f}x)")
    print()
    for row in target_rows(cases):
        what = f"target {row[0].replace('`', '')} on {row[1].replace('`', '')}: {row[2]}"
        print(f"{what} -> {row[3]} {row[4].strip('*')} (per CPU-s {row[5]} {row[6]})")


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--repeats", type=int, default=None, help="timed repetitions per case (default 7; --quick: 1)")
    parser.add_argument("--steps", type=float, default=None, help="multiplies every case's timed steps (default 1)")
    parser.add_argument("--quick", action="store_true", help="smoke mode: every case briefly; writes only to --output")
    parser.add_argument(
        "--output", type=Path, default=None, help=f"the markdown report (default {DEFAULT_OUTPUT.relative_to(ROOT)})"
    )
    parser.add_argument("--only", default=None, help="run only the cases whose label or env id contains this text")
    args = parser.parse_args(argv)
    args.repeats = args.repeats if args.repeats is not None else (QUICK_REPEATS if args.quick else DEFAULT_REPEATS)
    args.steps = args.steps if args.steps is not None else (QUICK_SCALE if args.quick else 1.0)
    if args.repeats < 1:
        parser.error(f"--repeats must be >= 1, got {args.repeats}")
    if args.steps <= 0:
        parser.error(f"--steps must be > 0, got {args.steps}")
    return args


def report_path(args: argparse.Namespace) -> Path | None:
    """Where the markdown goes: ``--output``, else docs/benchmarks.md, except that ``--quick`` alone writes nothing."""
    if args.output is not None:
        return Path(args.output)
    return None if args.quick else DEFAULT_OUTPUT


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    torch.set_num_threads(1)
    command = shlex.join(["python", "benchmarks/bench_speed.py", *(sys.argv[1:] if argv is None else argv)])
    output = report_path(args)

    def log(message: str) -> None:
        print(message, file=sys.stderr, flush=True)

    with tempfile.TemporaryDirectory(prefix="bench_speed_") as workdir:
        cases = make_cases(args.steps, Path(workdir))
        if args.only:
            cases = [case for case in cases if args.only in case.label or args.only in case.env_id]
        if not cases:
            log(f"no case matches --only {args.only!r}")
            return 2
        start, load_before, commit = time.perf_counter(), _load(), git_commit()
        run_benchmark(cases, args.repeats, log)
        log(f"total {time.perf_counter() - start:.0f} s")
    print_table(cases)
    if output is not None:
        write_markdown(output, cases, args, command, machine_info(cases, load_before, commit))
        print(f"\nwrote {output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
