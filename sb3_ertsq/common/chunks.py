"""Chunked learning: many env steps and learning steps in one compiled call, for the native envs.

``learn()`` returns to Python after every env step to call the callbacks (SB3's protocol: ``callback.on_step()``
once per ``env.step()``). When no callback needs a given step (``sb3_ertsq.callbacks.periods``) and the env is a
:class:`~sb3_ertsq.vec_env.NativeVecEnv`, ``learn_chunk`` runs up to ``n_steps`` of (env step, learning
step) at once and returns at the first step that Python must see: an episode end that a callback or the log's dump
needs (the others' returns and lengths are kept for Monitor's statistics), a non-zero status of the step (a fault,
or a planner process's statuses), or the last of the ``n_steps``. What is learnt is the same, bit for bit, as
stepping one call at a time: the same two kernels run in the
same order on the same arrays (docs/architecture.md, "Chunked learning").

The algorithm's step is reached through one stub, :func:`algorithm_step`, that each algorithm's module overloads for
its own step StructRef type (:func:`chunk_step`), as the representation seam's functions are: one cached loop for
every algorithm, where a loop taking the step kernel as an argument (or a closure over it) would be compiled afresh
in every process, numba's cache matching neither.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import numba as nb
import numpy as np
from numba.core.extending import overload

from sb3_ertsq.common.kernels import STAT_REAL_TD, STAT_REAL_UPDATES
from sb3_ertsq.core.borrow import borrowed
from sb3_ertsq.vec_env.native_kernels import step_copies, workspace_views

#: A chunk's target duration, in seconds
CHUNK_SECONDS = 0.02
#: The first chunk's step limit
FIRST_CHUNK_STEPS = 256
#: The largest step limit of a chunk
MAX_CHUNK_STEPS = 1 << 20
#: The episodes one chunk may end before it returns, where nothing in Python needs to see each end
MAX_CHUNK_EPISODES = 1024

# The step StructRef types (their numba type classes) that algorithm_step is overloaded for.
CHUNKED_STEP_TYPES: set[type] = set()


def algorithm_step(a: Any) -> int:
    """The step of the algorithm whose StructRef ``a`` is: ``status = step(a)`` (compiled code; :func:`chunk_step`)."""
    raise NotImplementedError("algorithm_step runs in compiled code only; from Python call the step kernel itself")


def chunk_step(proxy: type, kernel: Any) -> None:
    """Make ``kernel`` the :func:`algorithm_step` of StructRefs of ``proxy`` (an algorithm's step StructRef class, made
    by ``define_struct``); called by the algorithm's class module, which only the learning process imports."""
    typeclass = proxy.typeclass  # type: ignore[attr-defined]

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
    a: Any,
    actions: np.ndarray,
    ints: np.ndarray,
    floats: np.ndarray,
    flags: np.ndarray,
    ended: np.ndarray,
    n_steps: int,
    max_ended: int,
    quiet_dumps: int,
    episodes: int,
) -> tuple[int, int, int, int]:
    """Up to ``n_steps`` of (env step, algorithm step); returns (steps taken, episodes ended on the last, its status,
    episodes ended in all).

    The return and length of every episode that ends go into ``ended`` (at least ``max_ended`` + n copies rows), in
    order; the chunk stops after the step on which the ``max_ended``-th ended (1: the first episode end), or on which
    the algorithm's step returned a non-zero status. With ``quiet_dumps`` > 0, a log dump that writes nowhere is due
    every ``quiet_dumps`` episodes (``episodes`` ended before the chunk): all it does, restart the mean real TD error
    (``TabularAlgorithm.dump_logs``), is done here, on the step where the dump falls.
    """
    # the env's arrays and the algorithm's struct borrowed (sb3_ertsq.core.borrow): counting the references of each
    # view on every step of the loop cost more than the env step itself
    a, actions, flags, ended = borrowed(a), borrowed(actions), borrowed(flags), borrowed(ended)
    views = workspace_views(borrowed(ints), borrowed(floats))
    done_length, done_ret = views[4], views[11]
    kind, max_steps = ints[0], ints[1]
    n_ended = n_done = 0
    for step in range(n_steps):
        n_done = step_copies(actions, flags, kind, max_steps, views)
        status = algorithm_step(a)
        if n_done:
            for k in range(actions.shape[0]):
                if flags[1, k]:
                    ended[n_ended, 0] = done_ret[k]
                    ended[n_ended, 1] = done_length[k]
                    n_ended += 1
            if quiet_dumps and (episodes + n_ended - n_done) // quiet_dumps != (episodes + n_ended) // quiet_dumps:
                a.stats[STAT_REAL_TD] = 0.0
                a.stats[STAT_REAL_UPDATES] = 0.0
        if status or n_ended >= max_ended:
            return step + 1, n_done, status, n_ended
    return n_steps, n_done, 0, n_ended


class BoundChunks(NamedTuple):
    """``learn_chunk`` bound to one ``learn()``'s arrays: ``run(n_steps, max_ended)`` and its ``ended`` rows."""

    run: Callable[[int, int, int, int], tuple[int, int, int, int]]
    ended: np.ndarray


def bind_chunk(
    learn_step: Callable[[], int], actions: np.ndarray, workspaces: tuple[np.ndarray, ...] | None
) -> BoundChunks | None:
    """``learn_chunk`` for the step ``learn_step`` binds (``bind_kernel``'s callable over ``a``), entered at the
    compiled code of these types, with room for :data:`MAX_CHUNK_EPISODES` ended episodes; None where chunks cannot
    run: no workspaces (envs that step in Python), or a step whose type has no :func:`chunk_step`."""
    bound: tuple[Any, ...] = getattr(learn_step, "args", ())
    if workspaces is None or len(bound) != 1 or type(nb.typeof(bound[0])) not in CHUNKED_STEP_TYPES:
        return None
    ended = np.zeros((MAX_CHUNK_EPISODES + actions.shape[0], 2), dtype=np.float64)
    args = (bound[0], actions, *workspaces, ended)
    entry_point: Any = learn_chunk.compile((*(nb.typeof(arg) for arg in args), nb.int64, nb.int64, nb.int64, nb.int64))
    return BoundChunks(functools.partial(entry_point, *args), ended)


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
