"""The learner's handle on the planner process: start it, talk to it, wait for it, stop it.

:class:`PlannerProcess` is what a model with ``planner="lockstep"`` or ``"async"`` holds while it learns. It starts the
process (lazily, on the first ``learn()``) as a fresh interpreter running ``python -m sb3_ertsq.planning.process``,
with the shared blocks and its end of the connection passed as open descriptors (:mod:`.protocol`): the planner
imports this package only, so scripts without a ``__main__`` guard, notebooks and ``python -c`` start it alike. It
waits until the process has loaded its compiled kernels and says so, and stops it in bounded stages (a stop message
and a grace period, SIGTERM, SIGKILL) on ``close()``, garbage collection or interpreter exit.
"""

from __future__ import annotations

import multiprocessing
import os
import subprocess
import sys
import time
import weakref
from collections.abc import Callable, Mapping
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import numpy as np

from sb3_ertsq.planning.process import kernels as pk
from sb3_ertsq.planning.process.protocol import PlannerError, PlannerSettings, PlannerTimeoutError, backoff
from sb3_ertsq.planning.process.shared_arrays import SharedBlock
from sb3_ertsq.representation.base import Representation

# Stopping: the grace period after the stop message, then after SIGTERM, before SIGKILL (seconds).
STOP_GRACE_S = 2.0
TERMINATE_GRACE_S = 1.0
# The longest a planner may take to start, load (or compile) its kernels and report ready (seconds).
START_TIMEOUT_S = 300.0
# The folder holding the package: put first on the planner's path, so that it imports this very copy of sb3_ertsq.
PACKAGE_PARENT = str(Path(__file__).resolve().parents[3])


def _alive(process: subprocess.Popen[bytes]) -> bool:
    return process.poll() is None


def _shutdown(process: subprocess.Popen[bytes], conn: Connection, blocks: list[SharedBlock], graceful: bool = True) -> None:
    """Stop the planner in bounded stages (only SIGKILL when not ``graceful``), then drop the learner's descriptors
    of the channel (finalizer-safe)."""
    if graceful and _alive(process):
        try:
            conn.send(("stop",))
        except OSError:
            pass
        _wait(process, STOP_GRACE_S)
    if graceful and _alive(process):
        process.terminate()
        _wait(process, TERMINATE_GRACE_S)
    if _alive(process):
        process.kill()
        process.wait()
    conn.close()
    for block in blocks:
        block.close()


def _wait(process: subprocess.Popen[bytes], seconds: float) -> None:
    try:
        process.wait(seconds)
    except subprocess.TimeoutExpired:
        pass


def _launch(fds: list[int]) -> subprocess.Popen[bytes]:
    """A fresh interpreter running the planner, inheriting only ``fds`` (its connection first)."""
    if os.name != "posix":
        raise PlannerError(
            f"planner='lockstep' and 'async' start the planner with POSIX descriptor passing, which {sys.platform} lacks; "
            "use planner='inline'"
        )
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([PACKAGE_PARENT, *filter(None, [env.get("PYTHONPATH")])])
    # -P (Python 3.11+): the planner's current folder is not put on its path, so no module of the user's shadows ours
    safe_path = ["-P"] if sys.version_info >= (3, 11) else []
    return subprocess.Popen(
        [sys.executable, *safe_path, "-m", "sb3_ertsq.planning.process", str(fds[0])],
        pass_fds=fds,
        stdin=subprocess.DEVNULL,
        env=env,
    )


class PlannerProcess:
    """The learner's handle on the planner process of one model.

    :param mode: ``"lockstep"`` or ``"async"``
    :param model_block: the model's shared arrays (``q_table``, ``rng_state``, ``stats``, ``delta_q``, the tree, I_R)
    :param components: the model components in that block: buffer prefix -> their StructRef class
    :param representation: discrete(·), which planning indexes the models' tables by
    :param q_representation: how Q is read and written (the grid, or tile coding)
    :param record: the dtype of the algorithm's hyperparameters record, which the channel holds for both sides
    :param state_memory: I_R's capacity (the planner's leaf cache)
    :param n_envs: env copies per step; n_dims: the state's dimensions
    :param window: async: how many real steps the planner may fall behind (lockstep: n_envs)
    :param timeout: seconds the learner waits for an answer before :class:`PlannerTimeoutError`
    :param planner_seed_state: async: the planner's own PRNG state
    """

    def __init__(
        self,
        mode: str,
        model_block: SharedBlock,
        components: Mapping[str, Any],
        representation: Representation,
        q_representation: Representation,
        record: np.dtype,
        state_memory: int,
        n_envs: int,
        n_dims: int,
        window: int,
        timeout: float,
        planner_seed_state: np.ndarray,
    ) -> None:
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
                # the algorithm's hyperparameters: the learner writes them (a schedule refresh too), both sides read
                "hyperparameters": (record, (1,)),
            }
        )
        np.copyto(self.channel.arrays["planner_rng"], planner_seed_state)
        self.counters = self.channel.arrays["counters"]
        self.conn, child_conn = multiprocessing.Pipe()
        # the planner's descriptors are numbered as the learner's are: pass_fds keeps their numbers
        settings = PlannerSettings(
            mode=mode,
            model_fd=model_block.fd,
            model_layout=model_block.layout,
            channel_fd=self.channel.fd,
            channel_layout=self.channel.layout,
            components=dict(components),
            representation=representation,
            q_representation=q_representation,
            state_memory=state_memory,
        )
        try:
            self.process = _launch([child_conn.fileno(), model_block.fd, self.channel.fd])
        except BaseException:
            child_conn.close()
            self.conn.close()
            self.channel.close()
            raise
        child_conn.close()
        self._finalizer = weakref.finalize(self, _shutdown, self.process, self.conn, [self.channel])
        self._learning = False
        self._stats_seen = np.zeros(4)
        self.wait_s = 0.0  # the learner's time spent waiting for the planner during this learn()
        self._at_learn_start = (0, 0, 0)
        try:
            self._send(settings)
            self._expect("ready", START_TIMEOUT_S, "starting and loading its kernels")
        except BaseException:
            self.close()
            raise

    @property
    def record(self) -> np.ndarray:
        """The hyperparameters' record both sides read (shared memory)."""
        return self.channel.arrays["hyperparameters"]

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
        _wait(self.process, 0.5)
        code = self.process.returncode
        how = f"was killed by signal {-code}" if code is not None and code < 0 else f"exited with code {code}"
        if detail:
            how = "raised an exception"
        return PlannerError(f"the planner process (pid {self.process.pid}) {how}{detail}")

    def _send(self, message: Any) -> None:
        """Send ``message``; a planner that has exited meanwhile is reported as :meth:`_death` says (its traceback
        included), not as a broken pipe."""
        try:
            self.conn.send(message)
        except OSError:
            raise self._death() from None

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
            elif not _alive(self.process):
                raise self._death()
            if time.monotonic() > deadline:
                raise PlannerTimeoutError(
                    f"the planner process (pid {self.process.pid}) did not answer within {timeout:g} s while {doing}"
                )

    def wait_until(self, ready: Callable[[], bool], doing: str) -> None:
        """Wait (spin, yield, sleep) until ``ready()``; raise if the planner dies, faults or stops answering."""
        start = time.perf_counter()
        spins = 0
        counters = self.counters
        while not ready():
            spins += 1
            backoff(spins)
            if spins >= 200 and spins % 64 == 0:
                if counters[pk.PLANNER_FAULT]:
                    break
                if not _alive(self.process):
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
        return int(self.counters[pk.PLANNER_FAULT])

    # ---------------------------------------------------------------- learn() and the step
    def begin_learn(self, timeout: float) -> None:
        """Tell the planner that a ``learn()`` call starts (its values are in :attr:`record` already); ``timeout`` is
        the model's ``planner_timeout`` now (it may have been changed since the planner started)."""
        if not _alive(self.process):
            raise self._death()
        self.timeout = timeout
        self._send(("learn",))
        self._expect("learning", self.timeout, "starting to learn")
        self._learning = True
        self.wait_s = 0.0
        c = self.counters
        self._at_learn_start = (int(c[pk.INSERTED]), int(c[pk.PLANNED]), time.perf_counter_ns())

    @property
    def planning_steps(self) -> int:
        """T: the planning updates owed per real transition handed over."""
        return int(self.record["planning_steps"][0])

    def wait_for_progress(self) -> None:
        """async: wait until the planner has learnt or planned more (the learner's step was BLOCKED by the rate limiter
        or a full ring; either way the planner owes work, so progress comes unless it died or stopped)."""
        c = self.counters
        # the values the rate limiter saw, not the values now: the planner may have caught up in between
        seen = int(c[pk.BLOCKED_AT])
        self.wait_until(lambda: c[pk.CONSUMED] + c[pk.PLANNED] != seen, "room in the rate limiter")

    def wait_for_step(self) -> None:
        """Wait until every handed-over transition is learnt and its T planning updates are made."""
        c = self.counters
        owed = self.planning_steps * int(c[pk.INSERTED])
        self.wait_until(lambda: c[pk.PLANNED] >= owed and c[pk.CONSUMED] >= c[pk.INSERTED], "the planning updates of a step")

    def end_learn(self) -> None:
        """Drain (every handed-over step fully planned), then let the planner rest until the next ``learn()``."""
        if not self._learning:
            return
        try:
            self.wait_for_step()
            self._send(("rest",))
            self._expect("resting", self.timeout, "finishing this learn() call")
        finally:
            self._learning = False

    def statistics(self) -> dict[str, float]:
        """This ``learn()``'s achieved planning updates per real step, the planner's lag and the learner's waits."""
        c = self.counters
        inserted0, planned0, start_ns = self._at_learn_start
        steps = int(c[pk.INSERTED]) - inserted0
        elapsed = max((time.perf_counter_ns() - start_ns) / 1e9, 1e-9)
        return {
            "planner/updates_per_step": (int(c[pk.PLANNED]) - planned0) / steps if steps else float("nan"),
            "planner/lag_steps": float(int(c[pk.INSERTED]) - int(c[pk.CONSUMED])),
            "planner/owed_updates": float(self.planning_steps * int(c[pk.INSERTED]) - int(c[pk.PLANNED])),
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
        c = self.counters
        c[pk.PAUSE_REQUEST] = 1
        self.wait_until(lambda: bool(c[pk.PAUSE_ACK]), "the planner to pause")

    def resume(self) -> None:
        c = self.counters
        c[pk.PAUSE_REQUEST] = 0
        self.wait_until(lambda: not c[pk.PAUSE_ACK], "the planner to resume")

    @property
    def learning(self) -> bool:
        """Whether a ``learn()`` call is under way (between begin_learn and end_learn)."""
        return self._learning

    @property
    def pid(self) -> int:
        return int(self.process.pid)

    @property
    def alive(self) -> bool:
        return self._finalizer.alive and _alive(self.process)

    def close(self, graceful: bool = True) -> None:
        """Stop the process (a stop message and 2 s, SIGTERM and 1 s, then SIGKILL) and drop the channel.

        Not ``graceful``: SIGKILL at once (a planner that stopped answering would only use up the grace periods).
        """
        if self._finalizer.detach() is not None:
            _shutdown(self.process, self.conn, [self.channel], graceful)
