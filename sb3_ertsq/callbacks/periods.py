"""Which calls of a callback matter: what lets ``learn()`` run many steps per compiled call (chunked learning).

SB3 calls ``callback.on_step()`` after every ``env.step()``. Most callbacks act on few of those calls (every
``save_freq`` calls, when ``n_steps`` timesteps have passed, at an episode end) and only count the others. Where a
callback's period is known, ``learn()`` on a native env runs the steps up to the next call that matters in one
compiled call (:mod:`sb3_ertsq.common.chunks`), advances the callback's counters over the calls it skipped as those
calls would have, and calls ``on_step()`` itself on the step that matters: the callback sees what it sees stepped on
every call. The last step of ``learn()`` is always a real call, and so is every step on which an episode ends, unless
no callback :func:`needs_episode_ends`.

A callback declares its period with these methods (every callback of this package has them):

- ``calls_until_due() -> int | None``: how many calls, the next one counted as 1, until the first call that may do
  anything but count, given that no episode ends before it; :data:`NEVER` if only episode ends matter; None if any
  call may matter (then ``learn()`` calls it on every step, as SB3 does);
- ``skip_calls(n, num_timesteps)`` (optional): count ``n`` calls that do nothing, the last at ``num_timesteps``;
  without it, ``n_calls += n`` and ``num_timesteps`` is set, as ``BaseCallback.on_step`` does;
- ``needs_episode_ends() -> bool`` (optional, True without it): whether the calls on which an episode ends matter.
  Where no callback's do (and no log dump is due), the chunk runs on through episode ends, and ``learn()`` adds
  their returns and lengths to Monitor's statistics (``ep_info_buffer``, the episode count) afterwards.

SB3's own callbacks are known here by their classes (:data:`SB3_PERIODS`): ``CheckpointCallback``, ``EvalCallback``,
``EveryNTimesteps``, ``StopTrainingOnMaxEpisodes``, ``ProgressBarCallback``, ``CallbackList``, and ``ConvertCallback``
without a function; a subclass is known only while it keeps their ``on_step`` and ``_on_step``. Any other callback,
a function passed as a callback included, is called on every step.
"""

from __future__ import annotations

import functools
import math
import numbers
from collections.abc import Callable, Iterable
from typing import Any

from stable_baselines3.common.callbacks import (
    BaseCallback,
    CallbackList,
    CheckpointCallback,
    ConvertCallback,
    EvalCallback,
    EveryNTimesteps,
    ProgressBarCallback,
    StopTrainingOnMaxEpisodes,
)

#: ``calls_until_due()`` of a callback that only episode ends can make act
NEVER = 2**62


def calls_until_due(callback: BaseCallback) -> int | None:
    """The calls of ``callback``, the next one counted as 1, until the first that may matter (module docstring); None:
    any may, call it on every step."""
    declared = getattr(callback, "calls_until_due", None)
    if callable(declared):
        due = declared()
    else:
        rule = _sb3_rule(callback)
        due = None if rule is None else rule[0](callback)
    if due is None:
        return None
    if not isinstance(due, numbers.Integral) or isinstance(due, bool) or due < 1:
        raise ValueError(f"{type(callback).__name__}.calls_until_due() must be an int >= 1 or None, got {due!r}")
    return int(due)


def skip_calls(callback: BaseCallback, n: int, num_timesteps: int) -> None:
    """Count ``n`` calls of ``callback`` that do nothing, the last one made at ``num_timesteps`` (module docstring)."""
    declared = getattr(callback, "skip_calls", None)
    if callable(declared):
        declared(n, num_timesteps)
        return
    rule = _sb3_rule(callback)
    (count_calls if rule is None else rule[1])(callback, n, num_timesteps)


def needs_episode_ends(callback: BaseCallback) -> bool:
    """Whether ``callback`` (given a period: :func:`calls_until_due` is not None) needs a real call on every step on
    which an episode ends."""
    declared = getattr(callback, "needs_episode_ends", None)
    if callable(declared):
        return bool(declared())
    rule = _sb3_rule(callback)
    return True if rule is None else rule[2](callback)


def count_calls(callback: BaseCallback, n: int, num_timesteps: int) -> None:
    """What ``BaseCallback.on_step`` does on ``n`` calls whose ``_on_step`` does nothing."""
    callback.n_calls += n
    callback.num_timesteps = num_timesteps


def earliest(callbacks: Iterable[BaseCallback]) -> int | None:
    """The first call due among ``callbacks`` (:data:`NEVER` for none, None if one is due on every call)."""
    due = NEVER
    for callback in callbacks:
        its = calls_until_due(callback)
        if its is None:
            return None
        due = min(due, its)
    return due


def calls_until_multiple(n_calls: int, freq: int) -> int:
    """Calls from ``n_calls`` made until the count is the next multiple of ``freq`` (a callback due every ``freq``)."""
    return freq - n_calls % freq


class EveryFreqCalls:
    """The declared period of a callback whose own ``on_step`` acts on every ``freq``-th call only and counts the
    others (mixed in before its ``BaseCallback`` base)."""

    freq: int
    n_calls: int

    def calls_until_due(self) -> int:
        """The next call whose count is a multiple of ``freq``."""
        return calls_until_multiple(self.n_calls, self.freq)

    def skip_calls(self, n: int, num_timesteps: int) -> None:
        # as such an on_step: the calls in between only count
        self.n_calls += n

    def needs_episode_ends(self) -> bool:
        return False


# ------------------------------------------------------------------ SB3's callbacks
def _every_n_calls(freq_attribute: str) -> Callable[[Any], int]:
    def due(callback: Any) -> int:
        freq = int(getattr(callback, freq_attribute))
        return calls_until_multiple(callback.n_calls, freq) if freq > 0 else NEVER

    return due


def _every_n_timesteps(callback: Any) -> int:
    # EveryNTimesteps acts on the first call at which num_timesteps - last_time_trigger >= n_steps
    model = callback.model
    left = callback.last_time_trigger + callback.n_steps - model.num_timesteps
    return max(1, math.ceil(left / model.n_envs))


def _convert(callback: Any) -> int | None:
    return NEVER if callback.callback is None else None


def _skip_children(callback: Any, n: int, num_timesteps: int) -> None:
    count_calls(callback, n, num_timesteps)
    for child in callback.callbacks:
        skip_calls(child, n, num_timesteps)


def _skip_progress_bar(callback: Any, n: int, num_timesteps: int) -> None:
    count_calls(callback, n, num_timesteps)
    callback.pbar.update(n * callback.training_env.num_envs)


def _never(callback: Any) -> bool:
    return False


def _any_child(callback: Any) -> bool:
    return any(needs_episode_ends(child) for child in callback.callbacks)


Rule = tuple[Callable[[Any], int | None], Callable[[Any, int, int], None], Callable[[Any], bool]]

#: SB3's callback classes -> (calls_until_due, skip_calls, needs_episode_ends) of theirs; StopTrainingOnMaxEpisodes
#: counts the dones of episode ends only
SB3_PERIODS: dict[type, Rule] = {
    CheckpointCallback: (_every_n_calls("save_freq"), count_calls, _never),
    EvalCallback: (_every_n_calls("eval_freq"), count_calls, _never),
    EveryNTimesteps: (_every_n_timesteps, count_calls, _never),
    StopTrainingOnMaxEpisodes: (lambda callback: NEVER, count_calls, lambda callback: True),
    ProgressBarCallback: (lambda callback: NEVER, _skip_progress_bar, _never),
    CallbackList: (lambda callback: earliest(callback.callbacks), _skip_children, _any_child),
    ConvertCallback: (_convert, count_calls, _never),
}


def _sb3_rule(callback: BaseCallback) -> Rule | None:
    """The rule of the SB3 class ``callback`` is, or a subclass of that keeps its ``on_step`` and ``_on_step``."""
    return _rule_of_class(type(callback))


@functools.cache
def _rule_of_class(kind: type) -> Rule | None:
    for base in kind.__mro__:
        rule = SB3_PERIODS.get(base)
        if rule is not None:
            same = all(getattr(kind, name) is getattr(base, name) for name in ("on_step", "_on_step"))
            return rule if same else None
    return None
