"""The TreeModel replay component in its own process: the planner's main loop and the learner's handle on it.

:class:`PlannerProcess` is what a model with ``planner="lockstep"`` or ``"async"`` holds. It starts the process
lazily (on the first ``learn()``), hands it the shared blocks by file descriptor, waits until the process has loaded
its compiled kernels and says so, and stops it in bounded stages (a stop message and a grace period, SIGTERM,
SIGKILL) on ``close()``, garbage collection or interpreter exit. Per-step data never goes through the pipe: only
the counters of :mod:`sb3_ertsq.planning.process.kernels` and the shared arrays do. The pipe carries the few messages
of the lifecycle (ready, learn, rest, stop, an error's traceback) and, by reaching EOF, tells an orphaned planner
that its learner died.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import threading
import time
import traceback
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from multiprocessing.connection import Connection
from multiprocessing.context import BaseContext
from multiprocessing.process import BaseProcess
from multiprocessing.reduction import recv_handle, send_handle
from typing import Any

import numpy as np

from sb3_ertsq.planning.process.shared_arrays import BlockLayout, SharedBlock

# What one planner_work call may do before the loop looks at its messages and the pause flag again (~10-50 µs).
MAX_UPDATES_PER_CALL = 256
# Stopping: the grace period after the stop message, then after SIGTERM, before SIGKILL (seconds).
STOP_GRACE_S = 2.0
TERMINATE_GRACE_S = 1.0
# The longest a planner may take to load (or compile) its kernels and report ready (seconds).
START_TIMEOUT_S = 300.0


class PlannerError(RuntimeError):
    """The planner process died, raised an exception, or could not start; the message says which and why."""


class PlannerTimeoutError(PlannerError, TimeoutError):
    """The planner process did not answer within ``planner_timeout`` seconds (stopped, or starved of CPU)."""


@dataclass(frozen=True)
class PlannerSettings:
    """What the planner process needs besides the two blocks: plain data, pickled once at start."""

    mode: str
    model_layout: BlockLayout
    channel_layout: BlockLayout
    grid_low: tuple[float, ...]
    grid_high: tuple[float, ...]
    grid_bins: tuple[int, ...]
    state_memory: int


def _backoff(spins: int) -> None:
    """Wait a little longer each time: spin first (a lockstep handover takes microseconds), then yield, then sleep."""
    if spins < 200:
        return
    if spins < 2000:
        os.sched_yield() if hasattr(os, "sched_yield") else time.sleep(0)
        return
    time.sleep(min(1e-3, 1e-5 * (spins - 1999)))


# ---------------------------------------------------------------------------------------------- the planner's side
def planner_main(conn: Connection, settings: PlannerSettings) -> None:
    """The planner process: attach the blocks, load the kernels, report ready, then plan until told to stop."""
    # Ctrl-C in a terminal reaches the whole process group: the learner decides when the planner stops.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        _plan(conn, settings)
    except (EOFError, BrokenPipeError, ConnectionResetError):
        pass  # the learner is gone: exit quietly, the memory goes with the last mapping
    except BaseException:
        try:
            conn.send(("error", traceback.format_exc()))
        except OSError:
            pass
        raise SystemExit(1) from None


def _plan(conn: Connection, settings: PlannerSettings) -> None:
    from sb3_ertsq.core.structs import bind_kernel, make_kernel_arrays
    from sb3_ertsq.planning.process import kernels as pk

    model = SharedBlock.attach(recv_handle(conn), settings.model_layout)
    channel = SharedBlock.attach(recv_handle(conn), settings.channel_layout)
    counters = channel.arrays["counters"]
    lockstep = settings.mode == "lockstep"
    arrays = {
        **model.arrays,
        **channel.arrays,
        "q": model.arrays["q_table"],
        # lockstep shares the learner's PRNG state and statistics (so the run is inline's, bit for bit); async has its own
        "rng": model.arrays["rng_state"] if lockstep else channel.arrays["planner_rng"],
        "stats": model.arrays["stats"] if lockstep else channel.arrays["planner_stats"],
        "leaf_cache": np.zeros(settings.state_memory, dtype=np.int64),
        "grid_low": np.array(settings.grid_low, dtype=np.float64),
        "grid_high": np.array(settings.grid_high, dtype=np.float64),
        "grid_bins": np.array(settings.grid_bins, dtype=np.int64),
        "mu": np.zeros(len(settings.grid_bins)),
        "next_point": np.zeros(len(settings.grid_bins)),
        "predicted_delta_q": np.zeros(model.arrays["q_table"].shape[1]),
    }
    struct = make_kernel_arrays(pk.ProcessPlannerArrays, arrays)
    leaf_cache = arrays["leaf_cache"]

    def bind(hyperparameters: tuple[Any, ...]) -> Callable[[], int]:
        return bind_kernel(pk.planner_work, struct, *hyperparameters, MAX_UPDATES_PER_CALL)

    # load (or compile) the kernel before saying ready, so that start-up is not mistaken for a hang
    work = bind((0, 0, 0.5, 0.0, 0.5))
    conn.send(("ready", os.getpid()))
    while True:
        message = conn.recv()  # resting between learn() calls: block until told what to do
        if message[0] == "stop":
            return
        if message[0] != "learn":
            raise ValueError(f"unknown message {message!r}")
        work = bind(message[1])
        leaf_cache[:] = 0  # the model may have been replaced (load, set_parameters) since the last learn()
        conn.send(("learning",))
        if _learn(conn, counters, work, pk) == "stop":
            return


def _learn(conn: Connection, counters: np.ndarray, work: Callable[[], int], pk: Any) -> str:
    """Plan until the learner says rest (return "rest") or stop; honour pause requests on the way."""
    spins, calls = 0, 0
    while True:
        if counters[pk.PAUSE_REQUEST]:
            counters[pk.PAUSE_ACK] = 1
            spins = 0
            while counters[pk.PAUSE_REQUEST]:
                spins += 1
                _backoff(spins)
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
        _backoff(spins)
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


# ---------------------------------------------------------------------------------------------- the learner's side
def resolve_context(start_method: str | BaseContext | None) -> BaseContext:
    """The multiprocessing context for the planner: the user's, or forkserver (spawn where there is none).

    ``fork`` is refused once other threads run in this process: a forked child gets copies of their locks.
    """
    if start_method is None:
        start_method = "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"
    context = mp.get_context(start_method) if isinstance(start_method, str) else start_method
    if context.get_start_method() == "fork" and threading.active_count() > 1:
        raise PlannerError(
            f"cannot fork the planner process: {threading.active_count()} threads run in this process (a forked child "
            "inherits their locks); use planner_start_method='forkserver' or 'spawn'"
        )
    return context


def start_methods() -> tuple[str, ...]:
    """The start methods this platform offers for the planner."""
    return tuple(mp.get_all_start_methods())


def _shutdown(process: BaseProcess, conn: Connection, blocks: list[SharedBlock], graceful: bool = True) -> None:
    """Stop the planner in bounded stages (only SIGKILL when not ``graceful``), then drop the learner's descriptors
    of the channel (finalizer-safe)."""
    if graceful and process.is_alive():
        try:
            conn.send(("stop",))
        except OSError:
            pass
        process.join(STOP_GRACE_S)
    if graceful and process.is_alive():
        process.terminate()
        process.join(TERMINATE_GRACE_S)
    if process.is_alive():
        process.kill()
        process.join()
    conn.close()
    for block in blocks:
        block.close()


class PlannerProcess:
    """The learner's handle on the planner process of one model.

    :param mode: ``"lockstep"`` or ``"async"``
    :param model_block: the model's shared arrays (``q_table``, ``rng_state``, ``stats``, ``delta_q``, the tree, I_R)
    :param settings: grid and I_R size, for the planner's own scratch arrays
    :param n_envs: env copies per step; n_dims: the state's dimensions
    :param window: async: how many real steps the planner may fall behind (lockstep: n_envs)
    :param timeout: seconds the learner waits for an answer before :class:`PlannerTimeoutError`
    :param context: the multiprocessing context that starts the process
    :param planner_seed_state: async: the planner's own PRNG state
    """

    def __init__(
        self,
        mode: str,
        model_block: SharedBlock,
        grid: tuple[np.ndarray, np.ndarray, np.ndarray],
        state_memory: int,
        n_envs: int,
        n_dims: int,
        window: int,
        timeout: float,
        context: BaseContext,
        planner_seed_state: np.ndarray,
    ) -> None:
        from sb3_ertsq.planning.process import kernels as pk

        self.pk = pk
        self.mode = mode
        self.n_envs = n_envs
        self.window = window
        self.timeout = timeout
        capacity = window + n_envs
        self.channel = SharedBlock.create(
            {
                "ring_state": (np.dtype(np.float64), (capacity, n_dims)),
                "ring_actions": (np.dtype(np.int64), (capacity,)),
                "ring_next_state": (np.dtype(np.float64), (capacity, n_dims)),
                "ring_rewards": (np.dtype(np.float64), (capacity,)),
                "ring_terminated": (np.dtype(np.bool_), (capacity,)),
                "counters": (np.dtype(np.int64), (pk.N_COUNTERS,)),
                "planner_rng": (planner_seed_state.dtype, planner_seed_state.shape),
                "planner_stats": (np.dtype(np.float64), (4,)),
                # β of the planning updates, written by the learner (a scheduled β changes during learn())
                "planning_learning_rate": (np.dtype(np.float64), (1,)),
            }
        )
        np.copyto(self.channel.arrays["planner_rng"], planner_seed_state)
        self.counters = self.channel.arrays["counters"]
        low, high, bins = grid
        settings = PlannerSettings(
            mode=mode,
            model_layout=model_block.layout,
            channel_layout=self.channel.layout,
            grid_low=tuple(float(x) for x in low),
            grid_high=tuple(float(x) for x in high),
            grid_bins=tuple(int(b) for b in bins),
            state_memory=state_memory,
        )
        self.conn, child_conn = context.Pipe()
        self.process = context.Process(  # type: ignore[attr-defined]
            target=planner_main, args=(child_conn, settings), name="sb3_ertsq-planner", daemon=True
        )
        self.process.start()
        child_conn.close()
        self._finalizer = weakref.finalize(self, _shutdown, self.process, self.conn, [self.channel])
        self._learning = False
        self._stats_seen = np.zeros(4)
        self.wait_s = 0.0  # the learner's time spent waiting for the planner during this learn()
        self._at_learn_start = (0, 0, 0)
        try:
            assert self.process.pid is not None
            send_handle(self.conn, model_block.fd, self.process.pid)
            send_handle(self.conn, self.channel.fd, self.process.pid)
            self._expect("ready", START_TIMEOUT_S, "loading its kernels")
        except BaseException:
            self.close()
            raise

    # ---------------------------------------------------------------- messages and waiting
    def _death(self) -> PlannerError:
        """The error that says how the planner ended, with its own traceback when it sent one."""
        detail = ""
        try:
            while self.conn.poll():
                message = self.conn.recv()
                if message[0] == "error":
                    detail = f"; its traceback:\n{message[1]}"
        except (EOFError, OSError):
            pass
        self.process.join(0.5)
        code = self.process.exitcode
        how = f"was killed by signal {-code}" if code is not None and code < 0 else f"exited with code {code}"
        if detail:
            how = "raised an exception"
        return PlannerError(f"the planner process (pid {self.process.pid}) {how}{detail}")

    def _expect(self, reply: str, timeout: float, doing: str) -> None:
        deadline = time.monotonic() + timeout
        while True:
            if self.conn.poll(min(0.05, max(0.0, deadline - time.monotonic()))):
                try:
                    message = self.conn.recv()
                except EOFError:
                    raise self._death() from None
                if message[0] == reply:
                    return
                if message[0] == "error":
                    raise PlannerError(
                        f"the planner process (pid {self.process.pid}) raised an exception while {doing}; its traceback:\n"
                        f"{message[1]}"
                    )
            elif not self.process.is_alive():
                raise self._death()
            if time.monotonic() > deadline:
                raise PlannerTimeoutError(
                    f"the planner process (pid {self.process.pid}) did not answer within {timeout:g} s while {doing}"
                )

    def wait_until(self, ready: Callable[[], bool], doing: str) -> None:
        """Wait (spin, yield, sleep) until ``ready()``; raise if the planner dies, faults or stops answering."""
        start = time.perf_counter()
        spins = 0
        counters, pk = self.counters, self.pk
        while not ready():
            spins += 1
            _backoff(spins)
            if spins >= 200 and spins % 64 == 0:
                if counters[pk.PLANNER_FAULT]:
                    break
                if not self.process.is_alive():
                    self.wait_s += time.perf_counter() - start
                    raise self._death()
                if time.perf_counter() - start > self.timeout:
                    self.wait_s += time.perf_counter() - start
                    raise PlannerTimeoutError(
                        f"the planner process (pid {self.process.pid}) made no progress for {self.timeout:g} s while the "
                        f"learner waited for {doing} (stopped, or starved of CPU); planner_timeout sets this deadline"
                    )
        self.wait_s += time.perf_counter() - start

    @property
    def fault(self) -> int:
        """The fault code of a planning update the planner refused (0 while none)."""
        return int(self.counters[self.pk.PLANNER_FAULT])

    # ---------------------------------------------------------------- learn() and the step
    def set_learning_rate(self, learning_rate: float) -> None:
        """β of the planning updates from now on: lockstep uses it from the next step handed over (as inline
        would), async from its next planning update."""
        self.channel.arrays["planning_learning_rate"][0] = learning_rate

    def begin_learn(self, hyperparameters: tuple[Any, ...], learning_rate: float, timeout: float) -> None:
        """Tell the planner the hyperparameters of this ``learn()`` call: (rule, T, γ, λ, ν), and β (which
        :meth:`set_learning_rate` may change during it); ``timeout`` is the model's ``planner_timeout`` now (it may
        have been changed since the planner started)."""
        if not self.process.is_alive():
            raise self._death()
        self.set_learning_rate(learning_rate)
        self.hyperparameters = hyperparameters
        self.timeout = timeout
        self.conn.send(("learn", hyperparameters))
        self._expect("learning", self.timeout, "starting to learn")
        self._learning = True
        self.wait_s = 0.0
        c, pk = self.counters, self.pk
        self._at_learn_start = (int(c[pk.INSERTED]), int(c[pk.PLANNED]), time.perf_counter_ns())

    def wait_for_progress(self) -> None:
        """async: wait until the planner has learnt or planned more (the learner's step was BLOCKED by the rate limiter
        or a full ring; either way the planner owes work, so progress comes unless it died or stopped)."""
        c, pk = self.counters, self.pk
        # the values the rate limiter saw, not the values now: the planner may have caught up in between
        seen = int(c[pk.BLOCKED_AT])
        self.wait_until(lambda: c[pk.CONSUMED] + c[pk.PLANNED] != seen, "room in the rate limiter")

    def wait_for_step(self) -> None:
        """Wait until every handed-over transition is learnt and its T planning updates are made."""
        c, pk = self.counters, self.pk
        owed = self.hyperparameters[1] * int(c[pk.INSERTED])
        self.wait_until(lambda: c[pk.PLANNED] >= owed and c[pk.CONSUMED] >= c[pk.INSERTED], "the planning updates of a step")

    def end_learn(self) -> None:
        """Drain (every handed-over step fully planned), then let the planner rest until the next ``learn()``."""
        if not self._learning:
            return
        try:
            self.wait_for_step()
            self.conn.send(("rest",))
            self._expect("resting", self.timeout, "finishing this learn() call")
        finally:
            self._learning = False

    def statistics(self) -> dict[str, float]:
        """This ``learn()``'s achieved planning updates per real step, the planner's lag and the learner's waits."""
        c, pk = self.counters, self.pk
        inserted0, planned0, start_ns = self._at_learn_start
        steps = int(c[pk.INSERTED]) - inserted0
        elapsed = max((time.perf_counter_ns() - start_ns) / 1e9, 1e-9)
        return {
            "planner/updates_per_step": (int(c[pk.PLANNED]) - planned0) / steps if steps else float("nan"),
            "planner/lag_steps": float(int(c[pk.INSERTED]) - int(c[pk.CONSUMED])),
            "planner/owed_updates": float(self.hyperparameters[1] * int(c[pk.INSERTED]) - int(c[pk.PLANNED])),
            "planner/learner_wait_fraction": self.wait_s / elapsed,
        }

    def take_planning_stats(self) -> np.ndarray:
        """async: the planner's (Σ|δ|, updates) of planning since the last call (its counters only grow)."""
        now = self.channel.arrays["planner_stats"].copy()
        delta = now - self._stats_seen
        self._stats_seen = now
        return delta

    # ---------------------------------------------------------------- pausing and stopping
    def pause(self) -> None:
        """async: wait until the planner stops touching the model (it finishes its current chunk of work)."""
        c, pk = self.counters, self.pk
        c[pk.PAUSE_REQUEST] = 1
        self.wait_until(lambda: bool(c[pk.PAUSE_ACK]), "the planner to pause")

    def resume(self) -> None:
        c, pk = self.counters, self.pk
        c[pk.PAUSE_REQUEST] = 0
        self.wait_until(lambda: not c[pk.PAUSE_ACK], "the planner to resume")

    @property
    def learning(self) -> bool:
        """Whether a ``learn()`` call is under way (between begin_learn and end_learn)."""
        return self._learning

    @property
    def alive(self) -> bool:
        return self._finalizer.alive and self.process.is_alive()

    def close(self, graceful: bool = True) -> None:
        """Stop the process (a stop message and 2 s, SIGTERM and 1 s, then SIGKILL) and drop the channel.

        Not ``graceful``: SIGKILL at once (a planner that stopped answering would only use up the grace periods).
        """
        if self._finalizer.detach() is not None:
            _shutdown(self.process, self.conn, [self.channel], graceful)
