"""Compiling the package's kernels ahead of time, so that the first ``learn()`` after installing loads them.

numba compiles a kernel the first time it runs and keeps the machine code in the package's cache folder
(:mod:`sb3_ertsq.core.numba_cache`); a cold first ``learn()`` spends seconds there. :func:`precompile` runs every
built-in algorithm briefly on the built-in envs — learning (each planner mode of the tree methods, whose planner
process compiles its own kernels), acting, saving and loading — and a gymnasium env through the fast path, which fills
the cache with what those uses need. ``make install`` runs it as ``sb3-ertsq compile``.

Kernels depend on the types of their arguments, not on the env's size or the hyperparameters' values, so a few
steps of each use compile all of it; other gymnasium envs whose observations are not float32 vectors, or
observations the wrappers give in another dtype, still compile on first use.

Not chosen: compiling in a background thread on ``import sb3_ertsq``. The forkserver that SB3's ``SubprocVecEnv``
and the planner process start from imports the package too (``sb3_ertsq/__init__.py`` preloads it there), so every
such server would compile as well, on the same cores; a planner started with ``fork`` is refused while other threads
run (``planner_process.resolve_context``), and a fork taken while numba holds its compiler lock leaves the child
deadlocked; and numba compiles under one global lock, so the first ``learn()`` would wait for it anyway. Nor numba's
ahead-of-time compiler (``numba.pycc``): numba marks it pending deprecation, it needs a C toolchain at install time,
and it exports C functions of signatures spelt out in numba's plain types, where every step kernel here takes a
StructRef and is entered through numba's dispatcher.
"""

from __future__ import annotations

import io
import time
from collections.abc import Callable, Sequence
from typing import Any

from sb3_ertsq.common.base_class import TabularAlgorithm
from sb3_ertsq.core.numba_cache import install
from sb3_ertsq.planning.tree_algorithm import TreeModelAlgorithm

# the built-in envs (their kernels are the same for both; both are run so that either id is warm)
BUILT_IN_ENVS = ("MountainCarEnv-v0", "MazeEnv-v0")
# a gymnasium env through the fast path (GymVecEnv): float32 observations, as the classic-control tasks give
GYM_ENV = "MountainCar-v0"
# env steps each use runs: enough for an episode end, a tree split and the planner's first round
STEPS = 300


def _exercise(model: TabularAlgorithm) -> None:
    """Learn, act, save and load ``model``: every compiled path a user of it meets."""
    model.learn(STEPS)
    env = model.get_env()
    assert env is not None
    observation = env.reset()
    assert isinstance(observation, dict)
    model.predict(observation, deterministic=False)
    buffer = io.BytesIO()
    model.save(buffer)
    buffer.seek(0)
    type(model).load(buffer)
    model.close()


def _uses(algorithms: Sequence[str], gym_env: bool) -> list[tuple[type[TabularAlgorithm], str, dict[str, Any]]]:
    """(class, env id, constructor arguments) of every use to run."""
    from sb3_ertsq.experiment.registry import ALGORITHMS

    uses: list[tuple[type[TabularAlgorithm], str, dict[str, Any]]] = []
    for key in algorithms:
        cls = ALGORITHMS[key]
        uses += [(cls, env_id, {}) for env_id in BUILT_IN_ENVS]
        if issubclass(cls, TreeModelAlgorithm):
            # the planner process loads (here: compiles) its own kernels
            uses += [(cls, BUILT_IN_ENVS[0], {"planner": planner}) for planner in cls.planner_modes if planner != "inline"]
    if gym_env:
        uses.append((ALGORITHMS["qlearning"], GYM_ENV, {}))
    return uses


def precompile(
    algorithms: Sequence[str] | None = None, gym_env: bool = True, log: Callable[[str], None] | None = None
) -> float:
    """Compile (or load) the kernels of ``algorithms`` into the package's cache; returns the seconds it took.

    :param algorithms: ``--algo`` keys (``sb3_ertsq.experiment.ALGORITHMS``), or one; None: all of them
    :param gym_env: also run a gymnasium env (MountainCar-v0) through the fast path of gymnasium envs
    :param log: called with a line per use (e.g. ``print``); None: silent
    """
    # imported here: importing sb3_ertsq need not load the experiment tools
    from sb3_ertsq.experiment.registry import ALGORITHMS

    if isinstance(algorithms, str):
        algorithms = [algorithms]
    keys = list(ALGORITHMS) if algorithms is None else list(algorithms)
    unknown = [key for key in keys if key not in ALGORITHMS]
    if unknown:
        raise ValueError(f"unknown algorithms {unknown}; choose among {list(ALGORITHMS)}")
    folder = install()
    start = time.perf_counter()
    # the runs write nothing but the cache: no TensorBoard, model files in memory
    for cls, env_id, kwargs in _uses(keys, gym_env):
        began = time.perf_counter()
        _exercise(cls(env_id, seed=0, **kwargs))
        if log is not None:
            settings = "".join(f", {name}={value!r}" for name, value in kwargs.items())
            log(f"{cls.__name__} on {env_id}{settings}: {time.perf_counter() - began:.1f} s")
    elapsed = time.perf_counter() - start
    if log is not None:
        log(f"compiled kernels are in {folder} ({elapsed:.1f} s)")
    return elapsed


__all__ = ["BUILT_IN_ENVS", "GYM_ENV", "precompile"]
