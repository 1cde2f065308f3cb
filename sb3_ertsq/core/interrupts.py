"""Ctrl-C during ``learn()``: the learning loop stops cleanly at the end of the step under way.

Python raises ``KeyboardInterrupt`` wherever the interpreter happens to be when the signal is handled. Inside
``learn()`` that can be between the env's step and the learning step (the observation to act from is then stale),
or inside C code that treats any exception as a failed conversion and drops it (a Ctrl-C was seen lost about one
time in eight when it arrived while numba's dispatcher examined a StructRef argument). So while ``learn()`` runs,
:class:`DeferredInterrupt` replaces Python's default SIGINT handler (and a SIGTERM handler that is Python's default
SIGINT handler, as the command line installs) by one that only records the signal; the loop checks the record after
every step and stops, and ``learn()`` then raises ``KeyboardInterrupt`` as usual. A second signal before the loop
stops raises at once. Outside the main thread, or when the program installed its own handlers, nothing changes.
"""

from __future__ import annotations

import signal
import threading
from types import FrameType, TracebackType


class DeferredInterrupt:
    """Records SIGINT (and SIGTERM handled as SIGINT) while active; ``pending[0]`` is True once one arrived."""

    def __init__(self) -> None:
        self.pending = [False]
        self._previous: dict[int, object] = {}

    def _record(self, signum: int, frame: FrameType | None) -> None:
        if self.pending[0]:
            # a second signal: the user insists
            raise KeyboardInterrupt
        self.pending[0] = True

    def __enter__(self) -> DeferredInterrupt:
        if threading.current_thread() is not threading.main_thread():
            return self
        for signum in (signal.SIGINT, signal.SIGTERM):
            if signal.getsignal(signum) is signal.default_int_handler:
                self._previous[signum] = signal.signal(signum, self._record)
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None, traceback: TracebackType | None) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)  # type: ignore[arg-type]
        self._previous = {}
