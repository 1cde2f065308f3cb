"""The experience table of Q-learning with experience replay: replacement rules, sampling, replay, save arrays."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numba as nb
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_ertsq.core.rng import randint, seed_state
from sb3_ertsq.er_q_learning.er_q_learning import table_replay
from sb3_ertsq.models.experience_table import ExperienceTable, table_add, table_sample
from sb3_ertsq.representation.uniform_grid import UniformGrid

# replay reads Q at the cells on the grid (of any size: its cells are not looked up) and stores no states
GRID = UniformGrid(2, [0.0], [1.0]).kernel()
NO_POINTS = np.zeros((0, 2, 1))

# Rewards from a small set so that ties are frequent.
experiences = st.lists(
    st.tuples(st.integers(0, 4), st.integers(0, 1), st.integers(0, 4), st.sampled_from([-1.0, 0.0, 0.5, 2.0]), st.booleans()),
    max_size=40,
)


def fill(table: ExperienceTable, added: list[tuple[int, int, int, float, bool]]) -> list[int]:
    return [table.add(*experience) for experience in added]


def stored(table: ExperienceTable) -> dict[int, tuple[int, int, int, float, bool]]:
    """Arrival number -> experience, for every stored slot."""
    return {table.arrival(slot): table.experience(slot) for slot in range(table.size)}


def assert_heap_order(table: ExperienceTable) -> None:
    for pos in range(1, table.size):
        parent, child = table.heap[(pos - 1) // 2], table.heap[pos]
        key_parent = (table.rewards[parent], -table.arrival(parent))
        key_child = (table.rewards[child], -table.arrival(child))
        assert key_parent <= key_child


@settings(max_examples=300, deadline=None)
@given(capacity=st.integers(1, 6), added=experiences)
def test_reward_replacement_keeps_best_by_reward_then_arrival(capacity: int, added: list) -> None:
    """Under replacement='reward' the table holds the M best experiences by (reward desc, arrival asc), in heap order."""
    table = ExperienceTable(capacity, "reward")
    for n, experience in enumerate(added):
        table.add(*experience)
        # brute force reference over everything offered so far
        best = sorted(range(n + 1), key=lambda k: (-added[k][3], k))[:capacity]
        assert stored(table) == {k: added[k] for k in best}
        assert_heap_order(table)
    assert table.n_added == len(added)
    assert table.size == min(len(added), capacity)
    ExperienceTable.from_arrays(table.arrays(), **{**table.config, "n_cells": 5, "n_actions": 2})


@settings(max_examples=200, deadline=None)
@given(capacity=st.integers(1, 6), added=experiences)
def test_time_replacement_keeps_last_m(capacity: int, added: list) -> None:
    """Under replacement='time' the table holds exactly the last M experiences added, arrival n in slot n mod M."""
    table = ExperienceTable(capacity, "time")
    slots = fill(table, added)
    assert slots == [n % capacity for n in range(len(added))]
    first = max(0, len(added) - capacity)
    assert stored(table) == {k: added[k] for k in range(first, len(added))}
    ExperienceTable.from_arrays(table.arrays(), **{**table.config, "n_cells": 5, "n_actions": 2})


def test_reward_replacement_ties_and_return_values() -> None:
    """A tie with the lowest reward drops the new experience; the latest of the tied lowest ones is evicted first."""
    table = ExperienceTable(3, "reward")
    assert fill(table, [(0, 0, 0, 1.0, False), (1, 0, 1, 1.0, False), (2, 0, 2, 5.0, False)]) == [0, 1, 2]
    # equal to the lowest: dropped
    assert table.add(3, 0, 3, 1.0, False) == -1
    # better than the lowest: evicts arrival 1 (lowest reward, later of the two tied), which sits in slot 1
    assert table.add(4, 0, 4, 3.0, False) == 1
    assert sorted(stored(table)) == [0, 2, 4]
    assert table.n_added == 5


@pytest.mark.parametrize("replacement", ["time", "reward"])
def test_sampling_draws_all_and_only_stored(replacement: str) -> None:
    """table_sample returns only stored slots, each about equally often, over a partly filled table."""
    table = ExperienceTable(10, replacement)
    fill(table, [(k, 0, k, float(k), False) for k in range(7)])
    rng = seed_state(3)
    draws = np.array([table_sample(table.struct(), rng) for _ in range(7000)])
    counts = np.bincount(draws, minlength=10)
    assert counts[7:].sum() == 0
    assert np.all(np.abs(counts[:7] - 1000) < 150)


def test_sampling_an_empty_table_draws_nothing() -> None:
    """An empty table samples -1 and leaves the rng state untouched; replay does nothing and returns 0."""
    table = ExperienceTable(4, "reward")
    rng = seed_state(0)
    before = rng.copy()
    q = np.ones((3, 2))
    assert table_sample(table.struct(), rng) == -1
    assert table_replay(GRID, q, table.struct(), NO_POINTS, 5, 0.5, 0.9, rng) == 0.0
    assert np.array_equal(rng, before) and np.all(q == 1.0)


def test_replay_is_eq3_on_uniform_draws() -> None:
    """table_replay applies eq. 3 to the slots table_sample would draw, and returns the sum of |TD errors|."""
    table = ExperienceTable(8, "time")
    fill(table, [(0, 0, 1, 0.5, False), (1, 1, 2, -1.0, False), (2, 0, 0, 2.0, True), (1, 0, 0, 0.0, False)])
    rng = seed_state(11)
    q_reference = np.random.default_rng(0).normal(size=(3, 2))
    q = q_reference.copy()
    rng_reference = rng.copy()
    total = table_replay(GRID, q, table.struct(), NO_POINTS, 25, 0.3, 0.8, rng)
    expected_total = 0.0
    for _ in range(25):
        s, a, s_next, r, terminal = table.experience(table_sample(table.struct(), rng_reference))
        # eq. 3 by hand
        target = r + (0.0 if terminal else 0.8 * q_reference[s_next].max())
        td_error = target - q_reference[s, a]
        q_reference[s, a] += 0.3 * td_error
        expected_total += abs(td_error)
    assert np.array_equal(q, q_reference)
    assert np.array_equal(rng, rng_reference)
    assert total == pytest.approx(expected_total, rel=1e-12)


def test_replay_terminal_drops_bootstrap() -> None:
    """Replaying a terminal experience targets r alone; a non-terminal one adds gamma max_a' Q(s', a') (eq. 3)."""
    for terminal, expected_q, expected_td in ((True, 0.5, 1.0), (False, 1.5, 3.0)):
        table = ExperienceTable(2, "time")
        table.add(0, 0, 1, 1.0, terminal)
        q = np.array([[0.0, 0.0], [4.0, 2.0]])
        assert table_replay(GRID, q, table.struct(), NO_POINTS, 1, 0.5, 0.5, seed_state(0)) == expected_td
        assert q[0, 0] == expected_q


@nb.njit  # not cached: a cached caller would keep a mutated callee's old code (the mutation check)
def _kernel(grid: Any, points: np.ndarray, q: np.ndarray, table: Any, rng: np.ndarray, n_steps: int) -> float:
    total = 0.0
    for _ in range(n_steps):
        s, a = randint(rng, q.shape[0]), randint(rng, q.shape[1])
        table_add(table, s, a, (s + 1) % q.shape[0], 1.0 if s == 0 else 0.0, s == 0)
        total += table_replay(grid, q, table, points, 5, 0.5, 0.9, rng)
        table_sample(table, rng)
    return total


@pytest.mark.parametrize("replacement", ["time", "reward"])
def test_callable_from_njit_and_round_trip(replacement: str) -> None:
    """The njit functions compose inside another njit kernel; from_arrays of copies continues bit-identically."""
    table = ExperienceTable(16, replacement)
    q, rng = np.zeros((6, 2)), seed_state(5)
    _kernel(GRID, NO_POINTS, q, table.struct(), rng, 50)
    transitions, rewards, heap, counters = (array.copy() for array in table.arrays().values())
    restored = ExperienceTable.from_arrays(
        {"transitions": transitions, "rewards": rewards, "heap": heap, "counters": counters},
        buffer_size=16,
        replacement=replacement,
        n_cells=6,
        n_actions=2,
    )
    assert restored.replacement == replacement and restored.size == 16 and restored.n_added == 50
    q_copy, rng_copy = q.copy(), rng.copy()
    _kernel(GRID, NO_POINTS, q, table.struct(), rng, 30)
    _kernel(GRID, NO_POINTS, q_copy, restored.struct(), rng_copy, 30)
    for original, copy in zip(table.arrays().values(), restored.arrays().values(), strict=True):
        assert np.array_equal(original, copy)
    assert np.array_equal(q, q_copy)


def _swap_heap_root(arrays: dict) -> None:
    arrays["heap"][[0, 1]] = arrays["heap"][[1, 0]]


DAMAGE: dict[str, tuple[type[Exception], Callable[[dict], None]]] = {
    "transitions dtype": (TypeError, lambda d: d.update(transitions=d["transitions"].astype(np.int32))),
    "rewards dtype": (TypeError, lambda d: d.update(rewards=d["rewards"].astype(np.float32))),
    "transitions shape": (ValueError, lambda d: d.update(transitions=d["transitions"][:, :4].copy())),
    "heap shape": (ValueError, lambda d: d.update(heap=d["heap"][:-1].copy())),
    "counters shape": (ValueError, lambda d: d.update(counters=np.zeros(2, dtype=np.int64))),
    "not an array": (TypeError, lambda d: d.update(rewards=d["rewards"].tolist())),
    "unknown rule": (ValueError, lambda d: d["counters"].__setitem__(0, 2)),
    "size too large": (ValueError, lambda d: d["counters"].__setitem__(1, 7)),
    "negative adds": (ValueError, lambda d: d["counters"].__setitem__(2, -1)),
    "size not min(adds, M)": (ValueError, lambda d: d["counters"].__setitem__(1, 4)),
    "heap order broken": (ValueError, _swap_heap_root),
    "heap not a permutation": (ValueError, lambda d: d["heap"].__setitem__(0, d["heap"][1])),
    "negative cell": (ValueError, lambda d: d["transitions"].__setitem__((2, 0), -3)),
    "cell out of range": (ValueError, lambda d: d["transitions"].__setitem__((2, 2), 9)),
    "bad terminal flag": (ValueError, lambda d: d["transitions"].__setitem__((1, 3), 2)),
    "duplicate arrival": (ValueError, lambda d: d["transitions"].__setitem__((1, 4), d["transitions"][0, 4])),
    "arrival from the future": (ValueError, lambda d: d["transitions"].__setitem__((1, 4), 99)),
    "NaN reward": (ValueError, lambda d: d["rewards"].__setitem__(0, np.nan)),
}


@pytest.mark.parametrize("damage", sorted(DAMAGE))
def test_from_arrays_refuses_damaged_arrays(damage: str) -> None:
    """from_arrays refuses each kind of damage with the right exception type."""
    table = ExperienceTable(5, "reward")
    fill(table, [(k % 5, k % 2, (k + 1) % 5, float(k % 3), k % 4 == 0) for k in range(9)])
    ExperienceTable.from_arrays(table.arrays(), **{**table.config, "n_cells": 5, "n_actions": 2})
    arrays = {name: array.copy() for name, array in table.arrays().items()}
    error, damage_fn = DAMAGE[damage]
    damage_fn(arrays)
    with pytest.raises(error):
        ExperienceTable.from_arrays(arrays, buffer_size=5, replacement="reward", n_cells=5, n_actions=2)


def as_arrays(transitions: np.ndarray, rewards: np.ndarray, heap: np.ndarray, counters: np.ndarray) -> dict:
    return {"transitions": transitions, "rewards": rewards, "heap": heap, "counters": counters}


def test_from_arrays_refuses_damaged_fifo_and_partial_tables() -> None:
    """from_arrays refuses a FIFO table with a used heap or a shuffled ring, and a partial table with stray slots."""
    table = ExperienceTable(4, "time")
    fill(table, [(k, 0, k, 0.0, False) for k in range(6)])
    transitions, rewards, heap, counters = (array.copy() for array in table.arrays().values())
    heap[0] = 0
    with pytest.raises(ValueError, match="heap"):
        ExperienceTable.from_arrays(as_arrays(transitions, rewards, heap, counters), buffer_size=4, replacement="time")
    transitions, rewards, heap, counters = (array.copy() for array in table.arrays().values())
    transitions[[0, 1]] = transitions[[1, 0]]
    with pytest.raises(ValueError, match="arrival"):
        ExperienceTable.from_arrays(as_arrays(transitions, rewards, heap, counters), buffer_size=4, replacement="time")
    partial = ExperienceTable(4, "reward")
    fill(partial, [(0, 0, 0, 1.0, False)])
    transitions, rewards, heap, counters = (array.copy() for array in partial.arrays().values())
    rewards[3] = 2.0
    with pytest.raises(ValueError, match="not filled"):
        ExperienceTable.from_arrays(as_arrays(transitions, rewards, heap, counters), buffer_size=4, replacement="reward")


@pytest.mark.parametrize(
    ("kwargs", "error"),
    [
        ({"buffer_size": 0}, ValueError),
        ({"buffer_size": -3}, ValueError),
        ({"buffer_size": 2.5}, TypeError),
        ({"buffer_size": True}, TypeError),
        ({"buffer_size": 4, "replacement": "oldest"}, ValueError),
    ],
)
def test_constructor_rejects_bad_arguments(kwargs: dict, error: type[Exception]) -> None:
    """Bad buffer_size or replacement raise an error naming the argument."""
    with pytest.raises(error, match=r"buffer_size|replacement"):
        ExperienceTable(**kwargs)


def test_add_rejects_bad_experiences() -> None:
    """The Python add refuses negative cells and non-finite rewards; the njit add refuses NaN rewards."""
    table = ExperienceTable(4, "reward")
    with pytest.raises(ValueError, match="s_next"):
        table.add(0, 0, -1, 0.0, False)
    with pytest.raises(ValueError, match="reward"):
        table.add(0, 0, 0, float("inf"), False)
    with pytest.raises(ValueError, match="NaN"):
        table_add(table.struct(), 0, 0, 0, float("nan"), False)
