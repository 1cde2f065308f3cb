"""β and ε as SB3 schedules: a constant, or a callable of the progress remaining (1 at the start of learning, 0 at
its end), as SB3's ``learning_rate`` and DQN's exploration schedule are.

The step kernels take β and ε as scalars (sb3_ertsq.core.structs); a model whose β or ε is scheduled
re-binds its kernel with the schedules' values every :data:`SCHEDULE_REFRESH_STEPS` vectorized steps, so its
hot loop stays the constant one's. The values are piecewise constant over those steps: 1/1,000 of a 100,000-step
budget per refresh at most, finer than DQN's ``train_freq`` of 4-16 steps per learning-rate update.

A schedule may reach the open bound of its range (β = 0) at progress remaining 0 only, as SB3's ``LinearSchedule``
to 0 and rl-zoo3's ``lin_<x>`` strings do: that value is taken once learning has made its last step, and no update
uses it.

A model file holds JSON, never pickles (sb3_ertsq.common.model_file): SB3's ``ConstantSchedule``,
``LinearSchedule`` and ``FloatSchedule`` of them are saved by their parameters and come back as the same
schedules, as is rl-zoo3's ``SimpleLinearSchedule`` (its ``lin_<x>``), as the SB3 ``LinearSchedule`` it equals;
any other callable cannot be, and is saved as the constant it had when saved, with a warning.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from typing import Any

from stable_baselines3.common.utils import ConstantSchedule, FloatSchedule, LinearSchedule

from sb3_ertsq.core.validation import check_real

Schedule = Callable[[float], float]

# vectorized steps between two refreshes of scheduled hyperparameters
SCHEDULE_REFRESH_STEPS = 100


def check_schedule(name: str, value: Any, low: float, high: float, low_open: bool = False) -> float | Schedule:
    """A constant checked as ``check_real`` would, or a callable whose values at progress 1, 0.5 and 0 are in range."""
    if callable(value):
        for progress in (1.0, 0.5, 0.0):
            schedule_value(name, value, progress, low, high, low_open)
        return value
    try:
        return check_real(name, value, low, high, low_open)
    except TypeError:
        raise TypeError(
            f"{name} must be a real number or a schedule (a callable of the progress remaining), got {value!r}"
        ) from None


def schedule_value(
    name: str, schedule: float | Schedule, progress_remaining: float, low: float, high: float, low_open: bool = False
) -> float:
    """The value of ``schedule`` at ``progress_remaining``, with an error naming the schedule when it is out of range."""
    if not callable(schedule):
        return float(schedule)
    value = schedule(progress_remaining)
    # at progress remaining 0 learning is over: an open bound is allowed there (see the module)
    try:
        return check_real(name, value, low, high, low_open and progress_remaining > 0.0)
    except (TypeError, ValueError) as error:
        raise ValueError(
            f"the schedule {schedule!r} of {name} gave {value!r} at progress remaining {progress_remaining:g}: {error}"
        ) from None


def exploration_schedule(
    exploration_rate: float | Schedule,
    exploration_fraction: float | None,
    exploration_initial_eps: float,
    exploration_final_eps: float | None,
) -> float | Schedule:
    """ε as DQN schedules it: linear from ``exploration_initial_eps`` to ``exploration_final_eps`` over the first
    ``exploration_fraction`` of learning, then constant; without a fraction, ``exploration_rate`` (a constant or a
    schedule). ``exploration_final_eps`` None means ``exploration_rate``."""
    if exploration_fraction is None:
        return exploration_rate
    if exploration_final_eps is None:
        if callable(exploration_rate):
            raise ValueError(
                "exploration_rate is a schedule and exploration_fraction asks for DQN's linear one: give one of them "
                "(or exploration_final_eps, the end of the linear schedule)"
            )
        exploration_final_eps = float(exploration_rate)
    return LinearSchedule(exploration_initial_eps, exploration_final_eps, exploration_fraction)


# ---------------------------------------------------------------------------------------------- model files
def schedule_to_json(name: str, value: Any, progress_remaining: float) -> Any:
    """``value`` as a model file holds it: a number, or SB3's schedules by their parameters (see the module)."""
    if not callable(value):
        return value
    if isinstance(value, FloatSchedule):
        return schedule_to_json(name, value.value_schedule, progress_remaining)
    if isinstance(value, ConstantSchedule):
        return {"schedule": "ConstantSchedule", "val": float(value.val)}
    if isinstance(value, LinearSchedule):
        return {
            "schedule": "LinearSchedule",
            "start": float(value.start),
            "end": float(value.end),
            "end_fraction": float(value.end_fraction),
        }
    if _is_zoo_linear_schedule(value):
        # rl-zoo3's lin_<x>: x * progress remaining, which is SB3's LinearSchedule(x, 0, 1)
        return {"schedule": "LinearSchedule", "start": float(value.initial_value), "end": 0.0, "end_fraction": 1.0}
    now = float(value(progress_remaining))
    warnings.warn(
        f"{name} is the schedule {value!r}, which a model file cannot hold without pickling: it is saved as its current "
        f"value {now:g}; pass it again when loading (load(path, {name}=...)) to go on with the schedule",
        UserWarning,
        stacklevel=4,
    )
    return now


def _is_zoo_linear_schedule(value: Any) -> bool:
    """Whether ``value`` is rl-zoo3's ``SimpleLinearSchedule`` (recognized by name: rl-zoo3 is an optional extra)."""
    kind = type(value)
    return (
        kind.__name__ == "SimpleLinearSchedule"
        and kind.__module__.split(".")[0] == "rl_zoo3"
        and isinstance(getattr(value, "initial_value", None), float)
    )


def schedule_from_json(name: str, value: Any) -> Any:
    """The inverse of :func:`schedule_to_json`; a malformed schedule raises ValueError naming it."""
    if not isinstance(value, dict):
        return value
    kind = value.get("schedule")
    parameters = {key: item for key, item in value.items() if key != "schedule"}
    expected = {"ConstantSchedule": ("val",), "LinearSchedule": ("start", "end", "end_fraction")}
    if kind not in expected or sorted(parameters) != sorted(expected[kind]):
        raise ValueError(f"{name} = {value!r} is not a saved schedule (known: {sorted(expected)})")
    numbers = [item for item in parameters.values() if isinstance(item, (int, float)) and not isinstance(item, bool)]
    if len(numbers) != len(parameters) or not all(math.isfinite(item) for item in numbers):
        raise ValueError(f"{name} = {value!r}: a schedule's parameters must be finite numbers")
    if kind == "ConstantSchedule":
        return ConstantSchedule(float(parameters["val"]))
    return LinearSchedule(float(parameters["start"]), float(parameters["end"]), float(parameters["end_fraction"]))
