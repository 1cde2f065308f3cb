"""Ctrl-C during ``learn()``: the learning loop stops cleanly at the end of the step under way.

Python raises ``KeyboardInterrupt`` wherever the interpreter happens to be when the signal is handled. Inside
``learn()`` that can be between the env's step and the learning step (the observation to act from is then stale),
or inside C code that treats any exception as a failed conversion and drops it (a Ctrl-C was seen lost about one
time in eight when it arrived while numba's dispatcher examined a StructRef argument). So while ``learn()`` runs,
:class:`DeferredInterrupt` replaces Python's default SIGINT handler (and a SIGTERM handler that is Python's default
SIGINT handler, as the command line installs) by one that only records the signal; the loop checks the record after
every step and stops, and ``learn()`` then raises ``KeyboardInterrupt`` as usual. A second signal before the loop
stops raises at once. Outside the main thread, or when the program installed its own handlers, nothing changes.

Outside ``learn()`` library code can turn the ``KeyboardInterrupt`` into another error: Optuna's journal lock, hit by
Ctrl-C while it waits, releases a lock it does not hold and raises ``RuntimeError("did not possess lock")`` in its
place, which a sweep would then record as one failed trial and go on. :class:`CountedInterrupts` counts every signal
while it is active (and :class:`DeferredInterrupt` too), so that the caller can see, from :func:`interrupts_received`,
that an error was a Ctrl-C and stop as one.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable
from types import FrameType, TracebackType
from typing import TypeVar

_RECEIVED = [0]  # SIGINTs (and SIGTERMs handled as SIGINT) that the handlers below have seen


def interrupts_received() -> int:
    """How many SIGINTs (and SIGTERMs handled as SIGINT) the handlers of this module have seen in this process."""
    return _RECEIVED[0]


def _count_then_raise(signum: int, frame: FrameType | None) -> None:
    # Python's default SIGINT handler, counted
    _RECEIVED[0] += 1
    raise KeyboardInterrupt


def _takes_over(handler: object) -> bool:
    # Python's default handler, or this module's counted one (a DeferredInterrupt inside CountedInterrupts)
    return handler is signal.default_int_handler or handler is _count_then_raise


_Self = TypeVar("_Self", bound="_Handlers")


class _Handlers:
    """Replaces Python's default SIGINT handler (and a SIGTERM handler that is it) while active, in the main thread."""

    def __init__(self) -> None:
        self._previous: dict[int, object] = {}

    def _handler(self) -> Callable[[int, FrameType | None], None]:
        raise NotImplementedError

    def __enter__(self: _Self) -> _Self:
        if threading.current_thread() is not threading.main_thread():
            return self
        for signum in (signal.SIGINT, signal.SIGTERM):
            if _takes_over(signal.getsignal(signum)):
                self._previous[signum] = signal.signal(signum, self._handler())
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None, traceback: TracebackType | None) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)  # type: ignore[arg-type]
        self._previous = {}


class CountedInterrupts(_Handlers):
    """Python's default SIGINT behaviour (``KeyboardInterrupt`` at once), each signal counted in
    :func:`interrupts_received`; ``received`` says whether one arrived while this was active."""

    def __init__(self) -> None:
        super().__init__()
        self._before = _RECEIVED[0]

    @property
    def received(self) -> bool:
        return _RECEIVED[0] != self._before

    def _handler(self) -> Callable[[int, FrameType | None], None]:
        return _count_then_raise


class DeferredInterrupt(_Handlers):
    """Records SIGINT (and SIGTERM handled as SIGINT) while active; ``pending[0]`` is True once one arrived."""

    def __init__(self) -> None:
        super().__init__()
        self.pending = [False]

    def _handler(self) -> Callable[[int, FrameType | None], None]:
        return self._record

    def _record(self, signum: int, frame: FrameType | None) -> None:
        _RECEIVED[0] += 1
        if self.pending[0]:
            # a second signal: the user insists
            raise KeyboardInterrupt
        self.pending[0] = True
