"""Validation of discrete actions: a bad action raises an error naming it and the space (never a bare ``assert``)."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces


def check_action(action: Any, space: spaces.Discrete) -> int:
    """``action`` as an int of ``space``: a Python or numpy integer, or a 0-d integer array.

    Floats (even ``1.0``), bools, strings, ``None`` and arrays of any other shape raise ``TypeError``;
    integers outside the space raise ``ValueError``.
    """
    if isinstance(action, (int, np.integer)) and not isinstance(action, bool):
        value = int(action)
    elif isinstance(action, np.ndarray) and action.shape == () and action.dtype.kind in "iu":
        value = int(action)
    else:
        raise TypeError(
            f"invalid action {action!r} ({type(action).__name__}) for action space {space}: "
            "expected an integer (int, numpy integer or 0-d integer array)"
        )
    if not space.start <= value < space.start + space.n:
        raise ValueError(
            f"invalid action {action!r} for action space {space}: "
            f"expected an integer in [{space.start}, {space.start + space.n})"
        )
    return value


def check_actions(actions: Any, space: spaces.Discrete, n_envs: int) -> np.ndarray:
    """``actions`` of ``n_envs`` copies as a fresh int64 array of shape (n_envs,), or an error naming the bad action."""
    try:
        array = np.asarray(actions)
    except (TypeError, ValueError) as error:
        raise TypeError(f"invalid actions {actions!r} for action space {space}: {error}") from None
    if array.dtype.kind not in "iu":
        raise TypeError(f"invalid actions {actions!r} for action space {space}: expected integers, got dtype {array.dtype}")
    if array.shape != (n_envs,):
        raise ValueError(
            f"invalid actions {actions!r} for action space {space}: expected shape ({n_envs},) "
            f"(one action per env copy), got shape {array.shape}"
        )
    # A plain loop over Python ints: numpy's vectorized checks cost microseconds on arrays this small.
    low = int(space.start)
    high = low + int(space.n)
    for k, value in enumerate(array.tolist()):
        if not low <= value < high:
            raise ValueError(f"invalid action {value} for env copy {k} (actions {actions!r}): outside action space {space}")
    return array.astype(np.int64)
