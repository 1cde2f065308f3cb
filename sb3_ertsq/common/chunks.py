"""Chunked learning: many env steps and learning steps in one compiled call, for the native envs.

``learn()`` returns to Python after every env step to call the callbacks (SB3's protocol: ``callback.on_step()``
once per ``env.step()``). When no callback needs a given step (``sb3_ertsq.callbacks.periods``) and the env is a
:class:`~sb3_ertsq.vec_env.native.NativeVecEnv`, :func:`learn_chunk` runs up to ``n_steps`` of (env step, learning
step) at once and returns at the first step that Python must see: an episode end (Monitor's infos, the episode
counter, the logs), a non-zero status of the step (a fault, or a planner process's statuses), or the last of the
``n_steps``. What is learnt is the same, bit for bit, as stepping one call at a time: the same two kernels run in the
same order on the same arrays (docs/architecture.md, "Chunked learning").

The algorithm's step is reached through one stub, :func:`algorithm_step`, that each algorithm's module overloads for
its own step StructRef type (:func:`chunk_step`), as the representation seam's functions are: one cached loop for
every algorithm, where a loop taking the step kernel as an argument (or a closure over it) would be compiled afresh
in every process, numba's cache matching neither.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import numba as nb
import numpy as np
from numba.core.extending import overload

from sb3_ertsq.vec_env.native_kernels import vec_step

# A chunk's target duration; the first chunk's step limit and the largest
CHUNK_SECONDS = 0.02
FIRST_CHUNK_STEPS = 256
MAX_CHUNK_STEPS = 1 << 20

# The step StructRef types (their numba type classes) that algorithm_step is overloaded for.
CHUNKED_STEP_TYPES: set[type] = set()


def algorithm_step(a: Any) -> int:
    """The step of the algorithm whose StructRef ``a`` is: ``status = step(a)`` (compiled code; :func:`chunk_step`)."""
    raise NotImplementedError("algorithm_step runs in compiled code only; from Python call the step kernel itself")


def chunk_step(typeclass: type, kernel: Any) -> None:
    """Make ``kernel`` the :func:`algorithm_step` of StructRefs of ``typeclass`` (an algorithm's step type class)."""

    @overload(algorithm_step, inline="always")
    def _impl(a: Any) -> Any:
        if not isinstance(a, typeclass):
            return None

        def impl(a: Any) -> int:  # (numba wants the stub's signature, annotations included)
            return kernel(a)

        return impl

    CHUNKED_STEP_TYPES.add(typeclass)


@nb.njit(cache=True, error_model="numpy")
def learn_chunk(
    a: Any, actions: np.ndarray, ints: np.ndarray, floats: np.ndarray, flags: np.ndarray, n_steps: int
) -> tuple[int, int, int]:
    """Up to ``n_steps`` of (env step, algorithm step); returns (steps taken, episodes ended on the last, its status).

    Stops after the first step on which an episode ended or the algorithm's step returned a non-zero status.
    """
    for step in range(n_steps):
        n_done = vec_step(actions, ints, floats, flags)
        status = algorithm_step(a)
        if n_done or status:
            return step + 1, n_done, status
    return n_steps, 0, 0


def bind_chunk(
    learn_step: Callable[[], int], actions: np.ndarray, workspaces: tuple[np.ndarray, ...] | None
) -> Callable[[int], tuple[int, int, int]] | None:
    """``n -> learn_chunk(a, actions, *workspaces, n)`` for the step ``learn_step`` binds (``bind_kernel``'s callable
    over ``a``), entered at the compiled code of these types; None where chunks cannot run: no workspaces (envs that
    step in Python), or a step whose type has no :func:`chunk_step`."""
    bound: tuple[Any, ...] = getattr(learn_step, "args", ())
    if workspaces is None or len(bound) != 1 or type(nb.typeof(bound[0])) not in CHUNKED_STEP_TYPES:
        return None
    args = (bound[0], actions, *workspaces)
    entry_point: Any = learn_chunk.compile((*(nb.typeof(arg) for arg in args), nb.int64))
    return functools.partial(entry_point, *args)


def chunk_size(size: int, taken: int, limit: int, seconds: float) -> int:
    """The step limit of the next chunk: about :data:`CHUNK_SECONDS` of learning, so that Ctrl-C (handled between
    chunks) and the training's own clock wait no longer than that; ``size`` was the limit of the chunk that ran
    ``taken`` steps of at most ``limit`` in ``seconds``."""
    if taken < limit or taken < size:
        return size  # cut short (an episode end, a status, a callback or schedule due): says little of the speed
    if seconds < CHUNK_SECONDS / 4:
        return min(2 * size, MAX_CHUNK_STEPS)
    if seconds > CHUNK_SECONDS:
        return max(size // 2, 1)
    return size
