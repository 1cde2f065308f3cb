"""The sample model of Dyna-Q (``transition_model="sample"``): counted outcomes per (s, a), drawn by their counts."""

from __future__ import annotations

from typing import Any

import numba as nb
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_ertsq import DynaQ
from sb3_ertsq.core.rng import seed_state
from sb3_ertsq.models.sample_model import SampleModel, sample_model_sample


@nb.njit  # not cached: a cached caller would keep a mutated callee's old code (the mutation check)
def _draw_many(model: Any, rng: np.ndarray, n: int) -> np.ndarray:
    draws = np.empty((n, 3), dtype=np.int64)
    for i in range(n):
        draws[i] = sample_model_sample(model, rng)
    return draws


def test_outcomes_are_counted_with_their_mean_rewards_and_drawn_by_their_counts() -> None:
    model = SampleModel(n_cells=5, n_actions=2)
    for s_next, reward, repeat in ((1, 1.0, 6), (2, -1.0, 3), (3, 0.5, 1)):
        for _ in range(repeat):
            model.update(0, 1, s_next, reward, terminal=s_next == 3)
    model.update(0, 1, 1, 3.0, terminal=False)  # a seventh (1, not terminal): mean reward (6 + 3) / 7
    assert model.distribution(0, 1) == [
        (1, False, pytest.approx(7 / 11), pytest.approx(9 / 7)),
        (2, False, pytest.approx(3 / 11), -1.0),
        (3, True, pytest.approx(1 / 11), 0.5),
    ]
    draws = _draw_many(model.struct(), seed_state(0), 110_000)
    assert np.all(draws[:, :2] == [0, 1])
    frequencies = np.bincount(draws[:, 2], minlength=3) / len(draws)
    np.testing.assert_allclose(frequencies, [7 / 11, 3 / 11, 1 / 11], atol=0.005)
    model.validate()


def test_a_pair_keeps_at_most_max_outcomes_and_a_new_one_takes_the_rarest_slot() -> None:
    model = SampleModel(n_cells=6, n_actions=1, max_outcomes=2)
    for s_next, repeat in ((1, 5), (2, 1), (3, 1)):
        for _ in range(repeat):
            model.update(0, 0, s_next, 0.0, False)
    assert [(row[0], row[2]) for row in model.distribution(0, 0)] == [(1, 5 / 6), (3, 1 / 6)]
    model.validate()


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 3), st.integers(0, 1), st.integers(0, 3), st.booleans()), max_size=60))
def test_the_model_stays_valid_and_counts_every_observation(observations: list[tuple[int, int, int, bool]]) -> None:
    """After any observations (at most 4 distinct outcomes per pair here, so none is dropped): the invariants hold and
    each pair's counts sum to its observations."""
    model = SampleModel(n_cells=4, n_actions=2, max_outcomes=8)
    for s, a, s_next, terminal in observations:
        model.update(s, a, s_next, float(s_next), terminal)
    model.validate()
    for s in range(4):
        for a in range(2):
            seen = sum(1 for o in observations if o[:2] == (s, a))
            assert int(model.counts[s, a].sum()) == seen
    assert model.n_observed_pairs == len({o[:2] for o in observations})


def _empty_first_slot(arrays: dict[str, np.ndarray]) -> None:
    arrays["counts"][0, 0, 0], arrays["outcomes"][0, 0, 0] = 0, (-1, 0)
    arrays["reward_sums"][0, 0, 0] = 0.0


def _same_outcome_twice(arrays: dict[str, np.ndarray]) -> None:
    arrays["outcomes"][0, 0, 1] = arrays["outcomes"][0, 0, 0]


BREAKAGES = {
    "a count without an outcome": (lambda arrays: arrays["counts"].__setitem__((0, 0, 2), 3), "exactly for the counted"),
    "a next cell out of range": (lambda arrays: arrays["outcomes"].__setitem__((0, 0, 0, 0), 9), r"in \[0, 4\)"),
    "a reward in an empty slot": (lambda arrays: arrays["reward_sums"].__setitem__((1, 1, 0), 2.0), "0.0 for empty"),
    "a slot after an empty one": (_empty_first_slot, "in order"),
    "one outcome in two slots": (_same_outcome_twice, "distinct"),
    "an unlisted pair": (lambda arrays: arrays["actions"].__setitem__((0, 0), 0), "actions"),
}


@pytest.mark.parametrize("breakage", list(BREAKAGES))
def test_broken_arrays_are_refused_naming_what_is_wrong(breakage: str) -> None:
    model = SampleModel(n_cells=4, n_actions=2, max_outcomes=3)
    model.update(0, 0, 1, 1.0, False)
    model.update(0, 0, 2, 1.0, False)
    arrays = {name: values.copy() for name, values in model.arrays().items()}
    SampleModel.from_arrays(arrays, **model.config)  # sound as saved
    breaking, message = BREAKAGES[breakage]
    breaking(arrays)
    with pytest.raises(ValueError, match=message):
        SampleModel.from_arrays(arrays, **model.config)


def test_on_a_deterministic_env_each_pair_has_one_outcome() -> None:
    model = DynaQ("MazeEnv-v0", seed=0, transition_model="sample", planning_steps=5).learn(5_000)
    counts = model.dyna_model.counts
    observed = counts[:, :, 0] > 0
    assert observed.sum() == model.dyna_model.n_observed_pairs > 50
    assert np.all(counts[:, :, 1:] == 0)  # 5-unit moves on a grid of 5-unit cells: one next cell per (cell, action)


def test_learning_continues_bit_for_bit_the_file_keeps_the_model_and_the_memory_is_checked(tmp_path: Any) -> None:
    straight = DynaQ("FrozenLake-v1", seed=4, transition_model="sample", max_outcomes=4).learn(6_000)
    model = DynaQ("FrozenLake-v1", seed=4, transition_model="sample", max_outcomes=4).learn(3_000)
    model.learn(3_000, reset_num_timesteps=False)
    np.testing.assert_array_equal(model.q_table, straight.q_table)
    model.save(tmp_path / "lake")
    loaded = DynaQ.load(tmp_path / "lake")
    assert loaded.transition_model == "sample" and loaded.max_outcomes == 4
    for name, array in model.dyna_model.arrays().items():
        np.testing.assert_array_equal(getattr(loaded.dyna_model, name), array)
    with pytest.raises(ValueError, match="transition_model must be one of"):
        DynaQ("FrozenLake-v1", transition_model="expected")
    with pytest.raises(ValueError, match="the sample model"):
        DynaQ("MazeEnv-v0", transition_model="sample", max_outcomes=1024, bins=2000)
