"""An indexed binary max-heap of integer keys, for prioritized sweeping (Moore & Atkeson 1993; Sutton & Barto,
section 8.4): push-or-raise and pop-max in O(log n), each key in the heap at most once.

Four arrays, so that the heap lives in a model's saved arrays and in numba kernels alike:

- ``keys`` (capacity,) int64 and ``priorities`` (capacity,) float64: the heap, ``meta[SIZE]`` entries long, the
  largest priority at 0;
- ``position`` (n_keys,) int64: where each key sits in the heap, -1 when it is not there;
- ``meta`` (N_META,) int64: the size.
"""

from __future__ import annotations

from typing import Any

import numba as nb
import numpy as np
from numba.experimental import structref

from sb3_ertsq.core.structs import StructType, define_struct

SIZE = 0
N_META = 1
ARRAY_NAMES = ("keys", "priorities", "position", "meta")


@structref.register
class PriorityQueueArraysType(StructType):
    pass


class PriorityQueueArrays(structref.StructRefProxy):
    """The heap as compiled code takes it: ``keys``, ``priorities``, ``position`` and ``meta`` (of :func:`new_heap`)."""


define_struct(PriorityQueueArrays, PriorityQueueArraysType, ARRAY_NAMES)


def new_heap(n_keys: int) -> dict[str, np.ndarray]:
    """Empty heap arrays for keys 0..n_keys-1."""
    return {
        "keys": np.zeros(n_keys, dtype=np.int64),
        "priorities": np.zeros(n_keys),
        "position": np.full(n_keys, -1, dtype=np.int64),
        "meta": np.zeros(N_META, dtype=np.int64),
    }


@nb.njit(cache=True)
def _swap(keys: np.ndarray, priorities: np.ndarray, position: np.ndarray, i: int, j: int) -> None:
    keys[i], keys[j] = keys[j], keys[i]
    priorities[i], priorities[j] = priorities[j], priorities[i]
    position[keys[i]] = i
    position[keys[j]] = j


@nb.njit(cache=True)
def _sift_up(keys: np.ndarray, priorities: np.ndarray, position: np.ndarray, i: int) -> None:
    while i > 0:
        parent = (i - 1) // 2
        if priorities[parent] >= priorities[i]:
            return
        _swap(keys, priorities, position, i, parent)
        i = parent


@nb.njit(cache=True)
def _sift_down(keys: np.ndarray, priorities: np.ndarray, position: np.ndarray, size: int, i: int) -> None:
    while True:
        largest, left = i, 2 * i + 1
        if left < size and priorities[left] > priorities[largest]:
            largest = left
        if left + 1 < size and priorities[left + 1] > priorities[largest]:
            largest = left + 1
        if largest == i:
            return
        _swap(keys, priorities, position, i, largest)
        i = largest


@nb.njit(cache=True)
def heap_push(queue: Any, key: int, priority: float) -> None:
    """Insert ``key`` with ``priority``; a key already queued keeps the larger of its two priorities."""
    keys, priorities, position, meta = queue.keys, queue.priorities, queue.position, queue.meta
    i = position[key]
    if i >= 0:
        if priority > priorities[i]:
            priorities[i] = priority
            _sift_up(keys, priorities, position, i)
        return
    size = meta[SIZE]
    keys[size] = key
    priorities[size] = priority
    position[key] = size
    meta[SIZE] = size + 1
    _sift_up(keys, priorities, position, size)


@nb.njit(cache=True)
def heap_pop(queue: Any) -> tuple[int, float]:
    """Remove and return (key, priority) of the largest priority; (-1, 0.0) when the heap is empty."""
    keys, priorities, position, meta = queue.keys, queue.priorities, queue.position, queue.meta
    size = meta[SIZE]
    if size == 0:
        return -1, 0.0
    key, priority = keys[0], priorities[0]
    size -= 1
    meta[SIZE] = size
    position[key] = -1
    if size > 0:
        keys[0], priorities[0] = keys[size], priorities[size]
        position[keys[0]] = 0
        _sift_down(keys, priorities, position, size, 0)
    return key, priority


def heap_problems(keys: np.ndarray, priorities: np.ndarray, position: np.ndarray, meta: np.ndarray) -> list[str]:
    """What is wrong with heap arrays read from a file (empty when they form a valid heap)."""
    size = int(meta[SIZE]) if meta.shape == (N_META,) else -1
    if not 0 <= size <= keys.shape[0] or keys.shape != priorities.shape or keys.shape[0] > position.shape[0]:
        return [f"the priority queue's size {size} or shapes do not fit its {keys.shape[0]} slots"]
    live = keys[:size]
    if np.any(live < 0) or np.any(live >= position.shape[0]):
        return ["the priority queue holds keys outside its range"]
    if not np.array_equal(position[live], np.arange(size)) or np.count_nonzero(position >= 0) != size:
        return ["the priority queue's positions do not match its keys"]
    children = np.arange(1, size)
    if not np.all(np.isfinite(priorities[:size])) or np.any(priorities[(children - 1) // 2] < priorities[children]):
        return ["the priority queue is not a max-heap of finite priorities"]
    return []
