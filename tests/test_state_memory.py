"""I_R: the bounded set of recorded continuous states (Algorithm 2 step 4) with reservoir sampling once full."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_ertsq.core.rng import randint, seed_state
from sb3_ertsq.models.state_memory import (
    StateMemory,
    state_memory_check,
    state_memory_draw,
    state_memory_record,
)


def test_same_state_stored_once():
    """Recording a state twice stores it once (exact float equality; -0.0 equals 0.0) and draws nothing."""
    memory, rng = StateMemory(2, 10), seed_state(0)
    before = rng.copy()
    row = memory.record([1.5, -2.0], rng)
    assert memory.record(np.array([1.5, -2.0]), rng) == row
    assert memory.record([0.0, 0.0], rng) != row
    assert memory.record([-0.0, 0.0], rng) == memory.record([0.0, -0.0], rng)
    assert len(memory) == 2 and memory.n_seen == 2
    assert np.array_equal(rng, before), "no random draw while the set is not full"
    assert [1.5, -2.0] in memory and [1.5, -2.0000001] not in memory


def test_size_is_bounded():
    """However many distinct states arrive, at most ``capacity`` are kept, all distinct and among those seen."""
    memory, rng = StateMemory(1, 50), seed_state(1)
    for k in range(1000):
        memory.record([float(k)], rng)
    states = memory.states()
    assert len(memory) == 50 and memory.n_seen == 1000
    assert len(np.unique(states)) == 50 and np.all((states >= 0) & (states < 1000))


def test_reservoir_is_uniform():
    """Once full, every distinct state seen is kept with probability capacity / n (chi-square on inclusion counts)."""
    capacity, n, trials = 10, 100, 3000
    rng = seed_state(12345)
    stream = np.arange(n, dtype=np.float64).reshape(-1, 1)
    kept = np.zeros(n)
    for _ in range(trials):
        memory = StateMemory(1, capacity)
        for state in stream:
            state_memory_record(memory.struct(), state, rng)
        kept[memory.states()[:, 0].astype(int)] += 1
    p = capacity / n
    expected = trials * p
    chi2 = float(np.sum((kept - expected) ** 2 / (expected * (1 - p))))
    # 99 degrees of freedom: mean 99, sd 14; a biased reservoir (e.g. keeping the first ones) gives thousands
    assert chi2 < 99 + 5 * 14
    assert abs(kept[:capacity].mean() - expected) < 0.1 * expected, "the first states are not favoured"


def test_draw_is_uniform_over_rows():
    """draw picks each stored row about equally often; an empty I_R refuses to draw."""
    memory, rng = StateMemory(2, 8), seed_state(2)
    with pytest.raises(ValueError, match="empty"):
        memory.draw(rng)
    assert state_memory_draw(memory.struct(), rng) == -1
    for k in range(5):
        memory.record([k, -k], rng)
    rows = np.array([state_memory_draw(memory.struct(), rng) for _ in range(5000)])
    assert np.allclose(np.bincount(rows, minlength=5) / rows.size, 0.2, atol=0.02)
    assert memory.draw(rng).tolist() in memory.states().tolist()


def reference_record(
    stored: list[tuple[float, ...]], n_seen: int, state: tuple[float, ...], capacity: int, rng: np.ndarray
) -> tuple[int, int]:
    """Algorithm R on a Python list, drawing from ``rng`` exactly as the kernel does; returns (row, n_seen)."""
    if state in stored:
        return stored.index(state), n_seen
    n_seen += 1
    if len(stored) < capacity:
        stored.append(state)
        return len(stored) - 1, n_seen
    row = randint(rng, n_seen)
    if row >= capacity:
        return -1, n_seen
    stored[row] = state
    return row, n_seen


@settings(max_examples=25, deadline=None)
@given(
    capacity=st.integers(1, 40),
    n_dims=st.integers(1, 3),
    pool=st.integers(1, 120),
    steps=st.integers(1, 600),
    seed=st.integers(0, 2**32 - 1),
)
def test_hash_table_consistent_under_evictions(capacity, n_dims, pool, steps, seed):
    """After long insert/evict sequences the rows equal a Python reservoir and the table indexes each row once."""
    gen = np.random.default_rng(seed)
    # few distinct values so that states repeat (as the maze's positions do) and hash chains collide
    states = gen.integers(-3, 4, size=(pool, n_dims)).astype(np.float64) * 0.5
    memory, rng, rng_ref = StateMemory(n_dims, capacity), seed_state(seed), seed_state(seed)
    stored: list[tuple[float, ...]] = []
    n_seen = 0
    for k in gen.integers(0, pool, size=steps):
        state = states[k]
        expected_row, n_seen = reference_record(stored, n_seen, tuple(state.tolist()), capacity, rng_ref)
        assert memory.record(state, rng) == expected_row
    assert state_memory_check(memory.rows, memory.table, memory.meta) == 0
    assert [tuple(row) for row in memory.states().tolist()] == stored
    assert memory.n_seen == n_seen
    for state in states:
        assert (state in memory) == (tuple(state.tolist()) in stored)


def test_from_arrays_round_trip_and_damage():
    """from_arrays restores an equal I_R and refuses damaged tables or rows."""
    memory, rng = StateMemory(2, 6), seed_state(4)
    for k in range(20):
        memory.record([k % 9, k % 4], rng)
    restored = StateMemory.from_arrays(memory.arrays(), **memory.config)
    for name, array in memory.arrays().items():
        assert np.array_equal(array, restored.arrays()[name])
    assert restored.record([100.0, 1.0], rng.copy()) == memory.record([100.0, 1.0], rng.copy())

    def damaged(name, edit):
        arrays = {key: value.copy() for key, value in memory.arrays().items()}
        edit(arrays[name])
        return arrays

    occupied = int(np.flatnonzero(memory.table >= 0)[0])
    cases = {
        "lost row": damaged("table", lambda t: t.__setitem__(occupied, -1)),
        "out of range": damaged("table", lambda t: t.__setitem__(occupied, 99)),
        "size": damaged("meta", lambda m: m.__setitem__(0, 7)),
        "duplicate": damaged("rows", lambda r: r.__setitem__(1, r[0])),
        "nan": damaged("rows", lambda r: r.__setitem__((0, 0), np.nan)),
    }
    for what, arrays in cases.items():
        with pytest.raises(ValueError, match="state memory arrays"):
            StateMemory.from_arrays(arrays, **memory.config)
            pytest.fail(what)
    with pytest.raises(ValueError, match="shape"):
        StateMemory.from_arrays({**memory.arrays(), "rows": np.zeros((5, 2))}, **memory.config)


def test_arguments_are_validated():
    """Bad sizes, states and rng states raise errors naming them."""
    with pytest.raises(ValueError, match="capacity"):
        StateMemory(2, 0)
    with pytest.raises(TypeError, match="n_dims"):
        StateMemory(2.0, 5)  # type: ignore[arg-type]
    memory = StateMemory(2, 5)
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        memory.record([1.0], seed_state(0))
    with pytest.raises(ValueError, match="finite"):
        memory.record([1.0, np.inf], seed_state(0))
    with pytest.raises(TypeError, match="rng"):
        memory.record([1.0, 2.0], np.zeros(4))
