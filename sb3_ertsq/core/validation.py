"""Argument checks shared by the algorithms: errors name the parameter, the value and what is allowed."""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np


def check_real(name: str, value: Any, low: float, high: float, low_open: bool = False, high_open: bool = False) -> float:
    """``value`` as a float within the interval; ``TypeError`` for non-numbers, ``ValueError`` outside it."""
    if isinstance(value, (bool, np.bool_)) or (not isinstance(value, (int, float)) and not hasattr(value, "__float__")):
        raise TypeError(f"{name} must be a real number, got {value!r}")
    number = float(value)
    too_low = number <= low if low_open else number < low
    too_high = number >= high if high_open else number > high
    if math.isnan(number) or too_low or too_high:
        interval = f"{'(' if low_open else '['}{low}, {high}{')' if high_open else ']'}"
        raise ValueError(f"{name} must lie in {interval}, got {value!r}")
    return number


def check_int(name: str, value: Any, low: int, high: int | None = None) -> int:
    """``value`` as an int >= low (and <= high); bools and floats are refused."""
    if isinstance(value, (bool, np.bool_)) or (
        not isinstance(value, int) and not (hasattr(value, "__index__") and not isinstance(value, float))
    ):
        raise TypeError(f"{name} must be an int, got {value!r}")
    number = int(value)
    if number < low or (high is not None and number > high):
        allowed = f">= {low}" if high is None else f"in [{low}, {high}]"
        raise ValueError(f"{name} must be {allowed}, got {value!r}")
    return number


def check_choice(name: str, value: Any, choices: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{name} must be one of {', '.join(repr(c) for c in choices)}, got {value!r}")
    return value


def check_vector(name: str, value: Any, n_dims: int, *, broadcast: bool = False) -> np.ndarray:
    """``value`` as a finite float64 vector of ``n_dims`` entries (a scalar is repeated when ``broadcast``)."""
    try:
        vector = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be an array of {n_dims} real numbers, got {value!r}") from None
    if broadcast and vector.ndim == 0:
        vector = np.full(n_dims, float(vector))
    if vector.shape != (n_dims,):
        raise ValueError(f"{name} must have shape ({n_dims},), got shape {vector.shape}")
    if not np.all(np.isfinite(vector)):
        raise ValueError(f"{name} must be finite, got {vector.tolist()}")
    return np.ascontiguousarray(vector)


def check_seed(seed: Any, bits: int | None = None) -> int | None:
    """A seed: an int or None; with ``bits``, one in [0, 2**bits - 1] (else any size: only its low 64 bits matter)."""
    if seed is None:
        return None
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise TypeError(f"seed must be an int or None, got {seed!r}")
    if bits is not None and not 0 <= seed < 2**bits:
        raise ValueError(f"seed must lie in [0, 2**{bits} - 1], got {seed}")
    return int(seed)


# The most planning (or replay) updates per real step: far above the paper's 5-15, below what would stall learn().
MAX_PLANNING_STEPS = 100_000


def physical_memory() -> int | None:
    """This machine's physical memory in bytes (None where it cannot be read)."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, ValueError, OSError):
        return None


def check_memory(owner: str, needs: dict[str, int]) -> None:
    """Refuse, before anything is allocated, arrays (``needs``: bytes by what they are) that would not fit in this
    machine's memory; the ValueError names each part and its size."""
    total, available = sum(needs.values()), physical_memory()
    if available is not None and total > available:
        parts = "; ".join(f"{what}: {size / 1e9:.3g} GB" for what, size in sorted(needs.items(), key=lambda kv: -kv[1]))
        raise ValueError(
            f"{owner} needs {total / 1e9:.3g} GB for its arrays but this machine has {available / 1e9:.3g} GB: {parts}"
        )


def shown(value: Any, limit: int = 80) -> str:
    """``repr(value)``, cut to ``limit`` characters, for error messages (a value read from a file or given on the
    command line can be megabytes long)."""
    text = repr(value)
    return text if len(text) <= limit else f"{text[: limit - 3]}..."
