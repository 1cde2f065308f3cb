"""I_R of Algorithms 2 and 4: the bounded set of recorded continuous states that planning starts from.

Algorithm 2 step 4 ("if i_t ∉ I_R then I_R ← {i_t}") keeps distinct states only (exact float equality: the
maze's positions repeat exactly). The set holds at most ``capacity`` states: while it is not full every new
distinct state is added; once full, reservoir sampling (Vitter's algorithm R) over the distinct states seen keeps
a uniform sample of them: the n-th new state replaces a uniformly chosen slot with probability capacity / n.
An evicted state that is seen again counts as new (the set cannot remember what it dropped).

Arrays (d = state dimensions, C = ``capacity``, H = the hash table size, a power of two >= 2C):

- ``rows`` (C, d) float64: the stored states; rows ``[0, size)`` are in use, the rest are zero.
- ``table`` (H,) int64: open addressing with linear probing, each slot -1 (empty) or the row index it holds;
  deletion by backward shift (no tombstones), so probe chains stay short under any insert/evict sequence.
- ``meta`` (2,) int64: ``[size, n_seen]`` (n_seen = distinct states offered, the reservoir's n).

Compiled code takes I_R as its StructRef :class:`StateMemoryArrays` (the three arrays as fields): the njit functions
``state_memory_record(memory, state, rng)`` and ``state_memory_draw(memory, rng)`` are what the compiled learning
loop calls.
"""

from __future__ import annotations

import math
from typing import Any

import numba as nb
import numpy as np
from numba.experimental import structref

from sb3_ertsq.core.rng import RNG_STATE_SIZE, randint
from sb3_ertsq.core.structs import StructType, define_struct
from sb3_ertsq.core.validation import check_int, check_vector
from sb3_ertsq.models.component import ModelComponent

SIZE, N_SEEN = 0, 1
META_SIZE = 2
ARRAY_NAMES = ("rows", "table", "meta")
_MANTISSA_SCALE = 9007199254740992.0  # 2**53


@structref.register
class StateMemoryArraysType(StructType):
    pass


class StateMemoryArrays(structref.StructRefProxy):
    """I_R as compiled code takes it: ``rows``, ``table`` and ``meta`` (module docstring) as fields."""


define_struct(StateMemoryArrays, StateMemoryArraysType, ARRAY_NAMES)


@nb.njit(cache=True, error_model="numpy")
def _mix(h: np.uint64, value: np.uint64) -> np.uint64:
    """Fold ``value`` into ``h`` with the SplitMix64 finalizer."""
    z = (h ^ value) + np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@nb.njit(cache=True, error_model="numpy")
def _hash(state: np.ndarray) -> np.uint64:
    """A hash with equal floats -> equal hashes (-0.0 and 0.0 alike): mantissa and exponent of each entry."""
    h = np.uint64(0)
    for x in state:
        if math.isfinite(x):
            mantissa, exponent = math.frexp(x)
            h = _mix(h, np.uint64(np.int64(mantissa * _MANTISSA_SCALE) + np.int64(1 << 54)))
            h = _mix(h, np.uint64(exponent + 4096))
        else:
            # inf and -inf hash by sign; NaN never equals anything, any hash will do
            h = _mix(h, np.uint64(1 if x > 0 else 2))
    return h


@nb.njit(cache=True, error_model="numpy")
def _equal(row: np.ndarray, state: np.ndarray) -> bool:
    for d in range(state.shape[0]):
        if row[d] != state[d]:
            return False
    return True


@nb.njit(cache=True, error_model="numpy")
def _find(rows: np.ndarray, table: np.ndarray, state: np.ndarray) -> tuple[Any, Any]:
    """(table slot, row) of ``state``, or (the empty slot where it would go, -1)."""
    mask = table.shape[0] - 1
    slot = np.int64(_hash(state) & np.uint64(mask))
    while True:
        row = table[slot]
        if row < 0 or _equal(rows[row], state):
            return slot, row
        slot = (slot + 1) & mask


@nb.njit(cache=True, error_model="numpy", inline="always")
def _delete(rows: np.ndarray, table: np.ndarray, row: int) -> None:
    """Remove ``row`` from the hash table; later entries of its probe chain shift back (no tombstones)."""
    mask = table.shape[0] - 1
    hole = np.int64(_hash(rows[row]) & np.uint64(mask))
    while table[hole] != row:
        hole = (hole + 1) & mask
    slot = hole
    while True:
        slot = (slot + 1) & mask
        moved = table[slot]
        if moved < 0:
            break
        home = np.int64(_hash(rows[moved]) & np.uint64(mask))
        # the entry may fill the hole unless its home lies cyclically in (hole, slot]
        if (slot > hole and (home <= hole or home > slot)) or (slot < hole and home <= hole and home > slot):
            table[hole] = moved
            hole = slot
    table[hole] = -1


@nb.njit(cache=True, error_model="numpy")
def state_memory_record(memory: Any, state: np.ndarray, rng: np.ndarray) -> int:
    """Algorithm 2 step 4 with a reservoir: the row now holding ``state``, or -1 when the reservoir declined it.

    A state already present is left alone (its row is returned, no random draw). ``state`` must be finite.
    """
    rows, table, meta = memory.rows, memory.table, memory.meta
    slot, row = _find(rows, table, state)
    if row < 0:
        meta[N_SEEN] += 1
        if meta[SIZE] < rows.shape[0]:
            row = meta[SIZE]
            meta[SIZE] += 1
        else:
            # algorithm R: keep the n-th distinct state with probability capacity / n, in a uniform slot
            row = randint(rng, meta[N_SEEN])
            if row < rows.shape[0]:
                _delete(rows, table, row)
                slot = _find(rows, table, state)[0]
            else:
                row = -1
        if row >= 0:
            for d in range(state.shape[0]):
                rows[row, d] = state[d]
            table[slot] = row
    return row


@nb.njit(cache=True, error_model="numpy")
def state_memory_draw(memory: Any, rng: np.ndarray) -> int:
    """Algorithm 4 step 2: a uniformly drawn row of I_R, or -1 when it is empty."""
    size = memory.meta[SIZE]
    if size == 0:
        return -1
    return randint(rng, size)


@nb.njit(cache=True, error_model="numpy")
def state_memory_contains(rows: np.ndarray, table: np.ndarray, state: np.ndarray) -> int:
    """The row holding ``state``, or -1."""
    return _find(rows, table, state)[1]


@nb.njit(cache=True, error_model="numpy")
def state_memory_check(rows: np.ndarray, table: np.ndarray, meta: np.ndarray) -> int:
    """0 when the table indexes rows [0, size) exactly once each, every one findable; else an error code."""
    size = meta[SIZE]
    if not (0 <= size <= rows.shape[0] and meta[N_SEEN] >= size):
        return 1
    seen = np.zeros(rows.shape[0], dtype=np.int64)
    for slot in range(table.shape[0]):
        row = table[slot]
        if row < -1 or row >= size:
            return 2
        if row >= 0:
            seen[row] += 1
    for row in range(size):
        # each row once, and probing for it stops at its own row (no duplicates, no broken chain)
        if seen[row] != 1 or _find(rows, table, rows[row])[1] != row:
            return 3
    return 0


_CHECK_MESSAGES = {
    1: "meta [size, n_seen] out of range",
    2: "the hash table holds an index outside the stored rows",
    3: "the hash table does not index every stored row exactly once (duplicate or lost state)",
}


def _table_size(capacity: int) -> int:
    """The smallest power of two >= 2 * capacity (load factor <= 1/2)."""
    size = 4
    while size < 2 * capacity:
        size *= 2
    return size


class StateMemory(ModelComponent):
    """I_R: at most ``capacity`` distinct continuous states, a reservoir sample once full (see the module docstring).

    :param n_dims: dimensions d of the continuous state
    :param capacity: the most states kept
    """

    ARRAY_NAMES = ARRAY_NAMES
    struct_class = StateMemoryArrays
    description = "state memory (I_R)"

    def __init__(self, n_dims: int, capacity: int) -> None:
        self.n_dims = check_int("n_dims", n_dims, 1)
        self.capacity = check_int("capacity", capacity, 1)
        self.rows = np.zeros((self.capacity, self.n_dims), dtype=np.float64)
        self.table = np.full(_table_size(self.capacity), -1, dtype=np.int64)
        self.meta = np.zeros(META_SIZE, dtype=np.int64)

    @classmethod
    def array_bytes(cls, **config: Any) -> int:
        capacity, n_dims = int(config["capacity"]), int(config["n_dims"])
        return 8 * (capacity * n_dims + _table_size(capacity) + META_SIZE)

    @property
    def config(self) -> dict[str, Any]:
        return {"n_dims": self.n_dims, "capacity": self.capacity}

    def validate(self) -> None:
        """Raise ValueError unless the rows are finite and the hash table indexes the stored rows exactly once."""
        size = int(self.meta[SIZE]) if 0 <= self.meta[SIZE] <= self.capacity else 0
        if not np.all(np.isfinite(self.rows)) or np.any(self.rows[size:] != 0.0):
            raise ValueError("state memory arrays: rows hold NaN/infinite values or unused rows are not zero")
        code = state_memory_check(self.rows, self.table, self.meta)
        if code != 0:
            raise ValueError("state memory arrays: " + _CHECK_MESSAGES[code])

    def _state(self, state: Any) -> np.ndarray:
        return check_vector("state", state, self.n_dims)

    @staticmethod
    def _rng(rng: Any) -> np.ndarray:
        if not (isinstance(rng, np.ndarray) and rng.dtype == np.int64 and rng.shape == (RNG_STATE_SIZE,)):
            raise TypeError(f"rng must be an int64[{RNG_STATE_SIZE}] state from sb3_ertsq.core.rng.seed_state, got {rng!r}")
        return rng

    def record(self, state: Any, rng: np.ndarray) -> int:
        """Record ``state`` (Algorithm 2 step 4); the row holding it, or -1 when the reservoir declined it."""
        return int(state_memory_record(self.struct(), self._state(state), self._rng(rng)))

    def draw(self, rng: np.ndarray) -> np.ndarray:
        """A uniformly drawn recorded state (a copy); ValueError when nothing was recorded."""
        row = int(state_memory_draw(self.struct(), self._rng(rng)))
        if row < 0:
            raise ValueError("I_R is empty: record a state first")
        return self.rows[row].copy()

    def __contains__(self, state: Any) -> bool:
        return int(state_memory_contains(self.rows, self.table, self._state(state))) >= 0

    def __len__(self) -> int:
        return int(self.meta[SIZE])

    @property
    def n_seen(self) -> int:
        """Distinct states offered so far (evicted ones seen again count twice)."""
        return int(self.meta[N_SEEN])

    def states(self) -> np.ndarray:
        """A copy of the stored states, (len, d)."""
        return self.rows[: len(self)].copy()

    def __repr__(self) -> str:
        return f"StateMemory(n_dims={self.n_dims}, capacity={self.capacity}, size={len(self)}, n_seen={self.n_seen})"
