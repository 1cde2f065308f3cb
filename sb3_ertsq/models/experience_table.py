"""The experience table of Q-learning with experience replay (paper ref. [18], section 1 of the paper).

A fixed-capacity table of M discrete experiences (s, a, s', r, terminal), s and s' being Q-table cells, with the two
replacement rules of [18] once the table is full:

- ``"time"``: a FIFO ring; the oldest experience is dropped.
- ``"reward"``: the stored experience with the lowest reward is compared with the new one and the one with the larger
  reward is kept. Ties go to the earlier arrival: a new experience replaces the lowest one only if its reward is
  strictly larger, and among stored experiences sharing the lowest reward the most recent arrival is the one compared
  and evicted. Hence the invariant: the table holds exactly the M best experiences seen so far in the total order
  (reward descending, arrival ascending). A binary min-heap over slot indices, keyed by (reward, -arrival), finds the
  compared experience in O(1) and restores itself in O(log M).

All state lives in four preallocated arrays, so that compiled kernels take them as arguments and SB3 save/load
restores them bit-exactly as torch buffers:

==============  ==============  ===========================================================================
array           shape, dtype    content
==============  ==============  ===========================================================================
``transitions`` (M, 5) int64    per slot: s, a, s', terminal (0/1), arrival number (0, 1, 2, ... over all adds);
                                -1 everywhere in slots not yet filled
``rewards``     (M,) float64    per slot: r; 0.0 in slots not yet filled
``heap``        (M,) int64      ``"reward"``: ``heap[:size]`` are the filled slots in min-heap order of
                                (reward, -arrival), ``heap[size:]`` is -1; ``"time"``: unused, all -1
``counters``    (3,) int64      replacement rule (0 ``"time"``, 1 ``"reward"``), size, number of adds so far
==============  ==============  ===========================================================================

Slots ``0 .. size-1`` are always the stored experiences (slots fill in order, then are overwritten in place), and
``size == min(n_added, M)`` under both rules; uniform sampling draws a slot in ``[0, size)``.

Every operation is an ``@numba.njit`` function over the table's StructRef (:class:`ExperienceTableArrays`, the four
arrays as fields), callable from other compiled code; :class:`ExperienceTable` wraps them for construction,
validation and introspection.
"""

from __future__ import annotations

from typing import Any

import numba as nb
import numpy as np
from numba.experimental import structref

from sb3_ertsq.core.rng import randint
from sb3_ertsq.core.structs import StructType, define_struct
from sb3_ertsq.core.validation import check_choice, check_int
from sb3_ertsq.models.component import ModelComponent

REPLACEMENT_RULES = ("time", "reward")
TIME, REWARD = 0, 1

# transitions columns
COL_STATE, COL_ACTION, COL_NEXT_STATE, COL_TERMINAL, COL_ARRIVAL = 0, 1, 2, 3, 4
N_COLUMNS = 5
# counters entries
CTR_RULE, CTR_SIZE, CTR_ADDED = 0, 1, 2
N_COUNTERS = 3

ARRAY_NAMES = ("transitions", "rewards", "heap", "counters")


@structref.register
class ExperienceTableArraysType(StructType):
    pass


class ExperienceTableArrays(structref.StructRefProxy):
    """The experience table as compiled code takes it: its four arrays (module docstring) as fields."""


define_struct(ExperienceTableArrays, ExperienceTableArraysType, ARRAY_NAMES)


@nb.njit(cache=True, error_model="numpy")
def _heap_less(transitions: np.ndarray, rewards: np.ndarray, i: int, j: int) -> bool:
    """Whether slot ``i`` is worse than slot ``j``: lower reward, or the same reward and a later arrival."""
    if rewards[i] != rewards[j]:
        return rewards[i] < rewards[j]
    return transitions[i, COL_ARRIVAL] > transitions[j, COL_ARRIVAL]


@nb.njit(cache=True, error_model="numpy")
def _sift_up(transitions: np.ndarray, rewards: np.ndarray, heap: np.ndarray, pos: int) -> None:
    slot = heap[pos]
    while pos > 0:
        parent = (pos - 1) >> 1
        if not _heap_less(transitions, rewards, slot, heap[parent]):
            break
        heap[pos] = heap[parent]
        pos = parent
    heap[pos] = slot


@nb.njit(cache=True, error_model="numpy")
def _sift_down(transitions: np.ndarray, rewards: np.ndarray, heap: np.ndarray, pos: int, size: int) -> None:
    slot = heap[pos]
    while True:
        child = 2 * pos + 1
        if child >= size:
            break
        if child + 1 < size and _heap_less(transitions, rewards, heap[child + 1], heap[child]):
            child += 1
        if not _heap_less(transitions, rewards, heap[child], slot):
            break
        heap[pos] = heap[child]
        pos = child
    heap[pos] = slot


@nb.njit(cache=True, error_model="numpy")
def _write(
    transitions: np.ndarray,
    rewards: np.ndarray,
    slot: int,
    s: int,
    a: int,
    s_next: int,
    reward: float,
    terminal: bool,
    arrival: int,
) -> None:
    transitions[slot, COL_STATE] = s
    transitions[slot, COL_ACTION] = a
    transitions[slot, COL_NEXT_STATE] = s_next
    transitions[slot, COL_TERMINAL] = 1 if terminal else 0
    transitions[slot, COL_ARRIVAL] = arrival
    rewards[slot] = reward


@nb.njit(cache=True, error_model="numpy")
def table_add(table: Any, s: int, a: int, s_next: int, reward: float, terminal: bool) -> int:
    """Offer experience (s, a, s', r, terminal) to the table; returns the slot it was written to, -1 if it was dropped.

    Only the ``"reward"`` rule drops a new experience (when full and ``reward`` is not above the lowest stored).
    Raises ValueError for a NaN reward, which would break the heap order.
    """
    transitions, rewards, heap, counters = table.transitions, table.rewards, table.heap, table.counters
    if reward != reward:
        raise ValueError("experience table: the reward is NaN")
    capacity = transitions.shape[0]
    size = counters[CTR_SIZE]
    arrival = counters[CTR_ADDED]
    counters[CTR_ADDED] = arrival + 1
    if counters[CTR_RULE] == TIME:
        # FIFO ring: slot n mod M holds the n-th arrival, so the oldest one is overwritten
        slot = arrival % capacity
        _write(transitions, rewards, slot, s, a, s_next, reward, terminal, arrival)
        if size < capacity:
            counters[CTR_SIZE] = size + 1
        return slot
    if size < capacity:
        slot = size
        _write(transitions, rewards, slot, s, a, s_next, reward, terminal, arrival)
        heap[size] = slot
        counters[CTR_SIZE] = size + 1
        _sift_up(transitions, rewards, heap, size)
        return slot
    # Replacement by reward [18]: compare with the worst stored experience (heap root); ties keep the stored one
    slot = heap[0]
    if not reward > rewards[slot]:
        return -1
    _write(transitions, rewards, slot, s, a, s_next, reward, terminal, arrival)
    _sift_down(transitions, rewards, heap, 0, size)
    return slot


@nb.njit(cache=True, error_model="numpy")
def table_sample(table: Any, rng: np.ndarray) -> int:
    """A slot drawn uniformly from the stored experiences (one draw from ``rng``); -1, drawing nothing, if empty."""
    size = table.counters[CTR_SIZE]
    if size == 0:
        return -1
    return randint(rng, size)


class ExperienceTable(ModelComponent):
    """The experience table of Q-learning with experience replay (paper ref. [18]); layout in the module docstring.

    The arrays are public attributes; compiled kernels take :meth:`struct`. The wrapper's own methods are for
    tests, introspection and Python-side use; they call the same compiled functions.

    :param buffer_size: capacity M, the number of experiences kept (>= 1)
    :param replacement: ``"time"`` (drop the oldest) or ``"reward"`` (keep the M highest rewards; ties to earlier arrivals)
    :param n_cells: when given, stored cells must lie in [0, n_cells) (checked by :meth:`validate`)
    :param n_actions: when given, stored actions must lie in [0, n_actions)
    """

    ARRAY_NAMES = ARRAY_NAMES
    struct_class = ExperienceTableArrays
    description = "experience table"
    transitions: np.ndarray
    rewards: np.ndarray
    heap: np.ndarray
    counters: np.ndarray

    def __init__(
        self, buffer_size: int, replacement: str = "time", n_cells: int | None = None, n_actions: int | None = None
    ) -> None:
        capacity = check_int("buffer_size", buffer_size, 1)
        self.replacement = check_choice("replacement", replacement, REPLACEMENT_RULES)
        self.n_cells = None if n_cells is None else check_int("n_cells", n_cells, 1)
        self.n_actions = None if n_actions is None else check_int("n_actions", n_actions, 1)
        self.transitions = np.full((capacity, N_COLUMNS), -1, dtype=np.int64)
        self.rewards = np.zeros(capacity, dtype=np.float64)
        self.heap = np.full(capacity, -1, dtype=np.int64)
        self.counters = np.zeros(N_COUNTERS, dtype=np.int64)
        self.counters[CTR_RULE] = REPLACEMENT_RULES.index(replacement)

    @classmethod
    def array_bytes(cls, **config: Any) -> int:
        capacity = int(config["buffer_size"])
        return 8 * (capacity * (N_COLUMNS + 2) + N_COUNTERS)

    @property
    def config(self) -> dict[str, Any]:
        return {
            "buffer_size": self.capacity,
            "replacement": self.replacement,
            "n_cells": self.n_cells,
            "n_actions": self.n_actions,
        }

    def validate(self) -> None:
        """Raise ValueError unless the arrays hold a consistent table of this configuration."""
        transitions, rewards, counters = self.transitions, self.rewards, self.counters
        capacity = self.capacity
        rule, size, n_added = (int(v) for v in counters)
        if rule not in (TIME, REWARD):
            raise ValueError(f"counters[0] (replacement rule) must be 0 (time) or 1 (reward), got {rule}")
        if rule != REPLACEMENT_RULES.index(self.replacement):
            raise ValueError(f"the table holds replacement {REPLACEMENT_RULES[rule]!r}, expected {self.replacement!r}")
        if n_added < 0:
            raise ValueError(f"counters[2] (number of adds) must be >= 0, got {n_added}")
        if size != min(n_added, capacity):
            raise ValueError(f"counters[1] (size) must be min(adds, buffer_size) = {min(n_added, capacity)}, got {size}")
        stored, free = transitions[:size], transitions[size:]
        if np.any(free != -1) or np.any(rewards[size:] != 0.0):
            raise ValueError(f"slots {size}..{capacity - 1} are not filled yet and must hold -1 (rewards 0.0)")
        limits = {"cell": self.n_cells, "action": self.n_actions}
        for column, label, kind in ((COL_STATE, "s", "cell"), (COL_ACTION, "a", "action"), (COL_NEXT_STATE, "s'", "cell")):
            values = stored[:, column]
            if np.any(values < 0):
                raise ValueError(f"stored {label} must be >= 0, found {values.min()}")
            bound = limits[kind]
            if bound is not None and np.any(values >= bound):
                raise ValueError(f"stored {label} must be < {bound} (n_{kind}s), found {values.max()}")
        if np.any((stored[:, COL_TERMINAL] != 0) & (stored[:, COL_TERMINAL] != 1)):
            raise ValueError("stored terminal flags must be 0 or 1")
        if not np.all(np.isfinite(rewards[:size])):
            raise ValueError("stored rewards must be finite")
        arrival = stored[:, COL_ARRIVAL]
        if np.any(arrival < 0) or np.any(arrival >= n_added) or np.unique(arrival).size != size:
            raise ValueError(f"stored arrival numbers must be distinct and in [0, {n_added}), adds = counters[2]")
        if n_added <= capacity and np.any(arrival != np.arange(size)):
            raise ValueError("before the table is first full, slot k must hold the k-th arrival")
        if rule == TIME:
            self._validate_time(arrival, n_added)
        else:
            self._validate_heap(arrival, size)

    def _validate_time(self, arrival: np.ndarray, n_added: int) -> None:
        if np.any(self.heap != -1):
            raise ValueError("heap is unused under replacement='time' and must be all -1")
        # FIFO ring: slot k holds the latest arrival n with n mod M == k
        expected = np.arange(n_added - arrival.size, n_added)
        if not np.array_equal(np.sort(arrival), expected) or np.any(arrival % self.capacity != np.arange(arrival.size)):
            raise ValueError(f"replacement='time' must keep the last {arrival.size} arrivals, arrival n in slot n mod M")

    def _validate_heap(self, arrival: np.ndarray, size: int) -> None:
        heap = self.heap
        if np.any(heap[size:] != -1):
            raise ValueError(f"heap[{size}:] must be -1")
        order = heap[:size]
        if not np.array_equal(np.sort(order), np.arange(size)):
            raise ValueError(f"heap[:{size}] must be a permutation of the slots 0..{size - 1}")
        if size > 1:
            child = order[1:]
            parent = order[(np.arange(1, size) - 1) // 2]
            r_child, r_parent = self.rewards[child], self.rewards[parent]
            # min-heap of (reward, -arrival): the parent is never better than its children
            broken = (r_parent > r_child) | ((r_parent == r_child) & (arrival[parent] < arrival[child]))
            if np.any(broken):
                raise ValueError(f"heap order is broken at heap position {int(np.argmax(broken)) + 1}")

    @property
    def capacity(self) -> int:
        return int(self.transitions.shape[0])

    @property
    def size(self) -> int:
        return int(self.counters[CTR_SIZE])

    @property
    def n_added(self) -> int:
        """Number of experiences offered so far, dropped ones included."""
        return int(self.counters[CTR_ADDED])

    def __len__(self) -> int:
        return self.size

    def __repr__(self) -> str:
        return f"ExperienceTable(buffer_size={self.capacity}, replacement={self.replacement!r}, size={self.size})"

    def add(self, s: int, a: int, s_next: int, reward: float, terminal: bool) -> int:
        """Offer one experience; returns the slot written, -1 if dropped (see ``table_add``)."""
        for name, value in (("s", s), ("a", a), ("s_next", s_next)):
            check_int(name, value, 0)
        reward = float(reward)
        if not np.isfinite(reward):
            raise ValueError(f"reward must be finite, got {reward}")
        return int(table_add(self.struct(), int(s), int(a), int(s_next), reward, bool(terminal)))

    def experience(self, slot: int) -> tuple[int, int, int, float, bool]:
        """The experience ``(s, a, s', r, terminal)`` stored in ``slot`` (in ``[0, size)``)."""
        check_int("slot", slot, 0, self.size - 1)
        row = self.transitions[slot]
        return int(row[0]), int(row[1]), int(row[2]), float(self.rewards[slot]), bool(row[3])

    def arrival(self, slot: int) -> int:
        """The arrival number (0 for the first add) of the experience in ``slot``."""
        check_int("slot", slot, 0, self.size - 1)
        return int(self.transitions[slot, COL_ARRIVAL])
