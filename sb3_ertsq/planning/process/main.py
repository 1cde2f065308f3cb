"""The planner process itself: attach the shared blocks, load the planner's kernel, then plan until told to stop.

Run as ``python -m sb3_ertsq.planning.process FD`` by :class:`~sb3_ertsq.planning.process.planner.PlannerProcess`
(:mod:`sb3_ertsq.planning.process.protocol` gives the messages). It imports this package only, never the user's code.
"""

from __future__ import annotations

import os
import signal
import sys
import traceback
from collections.abc import Callable, Sequence
from multiprocessing.connection import Connection

import numpy as np

from sb3_ertsq.core.structs import bind_kernel, make_struct
from sb3_ertsq.planning.process import kernels as pk
from sb3_ertsq.planning.process.protocol import PlannerSettings, backoff
from sb3_ertsq.planning.process.shared_arrays import SharedBlock


def main(argv: Sequence[str] | None = None) -> int:
    """The planner's entry point: ``argv`` holds the descriptor of its end of the connection."""
    args = sys.argv[1:] if argv is None else list(argv)
    if len(args) != 1 or not args[0].isdigit():
        print("usage: python -m sb3_ertsq.planning.process FD (started by a learner, not by hand)", file=sys.stderr)
        return 2
    # Ctrl-C in a terminal reaches the whole process group: the learner decides when the planner stops.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    conn = Connection(int(args[0]))
    try:
        settings = conn.recv()
        if not isinstance(settings, PlannerSettings):
            raise TypeError(f"the first message must be the PlannerSettings, got {type(settings).__name__}")
        _plan(conn, settings)
    except (EOFError, BrokenPipeError, ConnectionResetError):
        pass  # the learner is gone: exit quietly, the memory goes with the last mapping
    except BaseException:
        try:
            conn.send(("error", traceback.format_exc()))
        except OSError:
            pass
        return 1
    return 0


def _plan(conn: Connection, settings: PlannerSettings) -> None:
    model = SharedBlock.attach(settings.model_fd, settings.model_layout)
    channel = SharedBlock.attach(settings.channel_fd, settings.channel_layout)
    counters = channel.arrays["counters"]
    lockstep = settings.mode == "lockstep"
    q = model.arrays["q_table"]
    n_dims = settings.representation.n_dims
    values = {
        **model.arrays,
        **channel.arrays,
        **{
            prefix: make_struct(kind, {name: model.arrays[f"{prefix}_{name}"] for name in kind.fields})
            for prefix, kind in settings.components.items()
        },
        "q": q,
        "q_representation": settings.q_representation.kernel(),
        # lockstep shares the learner's PRNG state and statistics (so the run is inline's, bit for bit); async has its own
        "rng": model.arrays["rng_state"] if lockstep else channel.arrays["planner_rng"],
        "stats": model.arrays["stats"] if lockstep else channel.arrays["planner_stats"],
        "leaf_cache": np.zeros(settings.state_memory, dtype=np.int64),
        "representation": settings.representation.kernel(),
        "mu": np.zeros(n_dims),
        "next_point": np.zeros(n_dims),
        "predicted_delta_q": np.zeros(q.shape[1]),
        "predicted_targets": np.zeros(q.shape[1]),
        "predicted_cells": np.zeros(q.shape[1], dtype=np.int64),
    }
    # load (or compile) the kernel before saying ready, so that start-up is not mistaken for a hang
    work = bind_kernel(pk.planner_work, make_struct(pk.ProcessPlannerArrays, values))
    leaf_cache = values["leaf_cache"]
    conn.send(("ready", os.getpid()))
    while True:
        message = conn.recv()  # resting between learn() calls: block until told what to do
        if message[0] == "stop":
            return
        if message[0] != "learn":
            raise ValueError(f"unknown message {message!r}")
        leaf_cache[:] = 0  # the model may have been replaced (load, set_parameters) since the last learn()
        conn.send(("learning",))
        if _learn(conn, counters, work) == "stop":
            return


def _learn(conn: Connection, counters: np.ndarray, work: Callable[[], int]) -> str:
    """Plan until the learner says rest (return "rest") or stop; honour pause requests on the way."""
    spins, calls = 0, 0
    while True:
        if counters[pk.PAUSE_REQUEST]:
            counters[pk.PAUSE_ACK] = 1
            spins = 0
            while counters[pk.PAUSE_REQUEST]:
                spins += 1
                backoff(spins)
                if spins % 512 == 0 and conn.poll():
                    return _answer(conn)
            counters[pk.PAUSE_ACK] = 0
        before = counters[pk.CONSUMED] + counters[pk.PLANNED]
        if work():
            # a refused planning update: the learner reads the fault code and raises; wait to be told to stop
            return _until_stop(conn)
        calls += 1
        if counters[pk.CONSUMED] + counters[pk.PLANNED] != before:
            spins = 0
            if calls % 4096 == 0 and conn.poll():
                return _answer(conn)
            continue
        spins += 1
        backoff(spins)
        if spins >= 200 and (spins % 64 == 0 or spins >= 2000) and conn.poll():
            return _answer(conn)


def _answer(conn: Connection) -> str:
    """The learner's message during learning: "rest" (answered) or "stop"; EOFError when the learner is gone."""
    message = conn.recv()
    if message[0] != "rest":
        return "stop"
    conn.send(("resting",))
    return "rest"


def _until_stop(conn: Connection) -> str:
    while True:
        message = conn.recv()
        if message[0] == "rest":
            conn.send(("resting",))
        else:
            return "stop"
