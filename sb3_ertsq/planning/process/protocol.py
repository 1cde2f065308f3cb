"""What the two sides of the planner process agree on: the settings sent at start, the messages, how each side waits.

The learner starts the planner as a fresh interpreter running ``python -m sb3_ertsq.planning.process FD``, where FD is
its end of a socket pair (a :class:`multiprocessing.connection.Connection`) and the two shared blocks are passed as
open descriptors, so the planner imports this package and nothing of the user's (no ``__main__`` guard is needed).
Over the connection go only the lifecycle's messages: the :class:`PlannerSettings` first, then

- planner -> learner: ``("ready", pid)`` once its kernels are loaded; ``("learning",)``, ``("resting",)`` answers;
  ``("error", traceback)`` before it exits on an exception;
- learner -> planner: ``("learn",)`` (a ``learn()`` call starts: the record in the channel holds its values),
  ``("rest",)`` (it ended), ``("stop",)``.

EOF on the connection tells an orphaned planner that its learner died. Per-step data never goes through it: only the
counters of :mod:`sb3_ertsq.planning.process.kernels` and the shared arrays do.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import Any

from sb3_ertsq.planning.process.shared_arrays import BlockLayout
from sb3_ertsq.representation.base import Representation


class PlannerError(RuntimeError):
    """The planner process died, raised an exception, or could not start; the message says which and why."""


class PlannerTimeoutError(PlannerError, TimeoutError):
    """The planner process did not answer within ``planner_timeout`` seconds (stopped, or starved of CPU)."""


@dataclass(frozen=True)
class PlannerSettings:
    """What the planner process needs besides the two blocks' memory: plain data, pickled once at start.

    :param mode: ``"lockstep"`` or ``"async"``
    :param model_fd: the descriptor number of the model's block in the planner (passed open at start)
    :param model_layout: where each learned array lies in it
    :param channel_fd: the descriptor number of the channel's block (the ring, counters, the record)
    :param channel_layout: where each of its arrays lies
    :param components: the model components in the model's block: buffer prefix -> their StructRef class
    :param representation: discrete(·), which the planning updates index the models' tables by
    :param q_representation: how Q is read and written (the grid, or tile coding)
    :param state_memory: I_R's capacity (the size of the planner's leaf cache)
    """

    mode: str
    model_fd: int
    model_layout: BlockLayout
    channel_fd: int
    channel_layout: BlockLayout
    components: dict[str, Any]
    representation: Representation
    q_representation: Representation
    state_memory: int


def backoff(spins: int) -> None:
    """Wait a little longer each time: spin first (a lockstep handover takes microseconds), then yield, then sleep."""
    if spins < 200:
        return
    if spins < 2000:
        os.sched_yield() if hasattr(os, "sched_yield") else time.sleep(0)
        return
    time.sleep(min(1e-3, 1e-5 * (spins - 1999)))
