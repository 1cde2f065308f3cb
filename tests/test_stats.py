"""sb3_ertsq.experiment.stats: paired differences and tests, Holm's correction, and the across-env aggregates."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_ertsq.experiment.stats import (
    holm,
    iqm,
    iqm_across_envs,
    paired_difference,
    performance_profile,
    probability_of_improvement,
)

scores = st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=3, max_size=30)


@settings(max_examples=40, deadline=None)
@given(scores, st.floats(-10, 10, allow_nan=False))
def test_a_constant_shift_is_found_exactly_whatever_the_scores_spread(values, shift):
    """Paired on the same seeds, b + c against b differs by c on every seed: the interval is c itself, however
    widely the scores themselves spread (two separate intervals would overlap for small c)."""
    shifted = [v + shift for v in values]
    result = paired_difference(shifted, values)
    differences = np.subtract(shifted, values)
    assert result.mean == pytest.approx(differences.mean())
    assert result.low == pytest.approx(result.mean) and result.high == pytest.approx(result.mean)
    assert result.better == int((differences > 0).sum()) and result.n == len(values)


def test_a_clear_paired_difference_has_an_interval_off_zero_and_a_small_p_value():
    rng = np.random.default_rng(1)
    base = rng.normal(0, 50, size=20)  # seeds that matter far more than the method
    better = base + 1.0 + rng.normal(0, 0.5, size=20)
    result = paired_difference(better, base)
    assert 0 < result.low < result.mean < result.high
    assert result.p_value < 1e-3 and result.better >= 18
    swapped = paired_difference(base, better)
    assert swapped.mean == pytest.approx(-result.mean) and swapped.p_value == pytest.approx(result.p_value)


def test_no_difference_at_all_is_p_one():
    values = [1.0, 2.0, 3.0]
    result = paired_difference(values, values)
    assert (result.mean, result.low, result.high, result.better, result.p_value) == (0.0, 0.0, 0.0, 0, 1.0)


@pytest.mark.parametrize(
    ("first", "second", "message"),
    [([1.0, 2.0], [1.0], "same length"), ([1.0], [2.0], ">= 2"), ([1.0, float("nan")], [1.0, 2.0], "finite")],
)
def test_bad_paired_scores_are_refused_saying_what_is_expected(first, second, message):
    with pytest.raises(ValueError, match=message):
        paired_difference(first, second)


def test_holm_adjusts_step_down():
    # sorted 0.01, 0.03, 0.04 -> 3 x 0.01, max(2 x 0.03, that), max(1 x 0.04, that)
    assert holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert holm([0.5, 0.9]) == pytest.approx([1.0, 1.0])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0, 1), min_size=1, max_size=12))
def test_holm_never_lowers_a_p_value_and_keeps_their_order(p_values):
    adjusted = holm(p_values)
    assert all(a >= p - 1e-15 and a <= 1.0 for a, p in zip(adjusted, p_values, strict=True))
    order = np.argsort(p_values, kind="stable")
    assert all(adjusted[i] <= adjusted[j] + 1e-15 for i, j in itertools.pairwise(order))


def test_holm_refuses_what_is_not_a_p_value():
    with pytest.raises(ValueError, match=r"in \[0, 1\]"):
        holm([0.5, 1.5])


def test_the_iqm_is_the_mean_of_the_middle_half():
    assert iqm([1, 2, 3, 4, 5, 6, 7, 1000]) == pytest.approx(4.5)  # 3, 4, 5, 6: the outlier does not count


def test_the_stratified_interval_brackets_the_iqm_and_is_a_point_without_spread():
    rng = np.random.default_rng(0)
    runs = {"a": rng.normal(0.5, 0.1, 20), "b": rng.normal(0.8, 0.05, 20)}
    result = iqm_across_envs(runs, resamples=2_000)
    assert result.low <= result.value <= result.high and result.high - result.low < 0.2
    flat = iqm_across_envs({"a": [0.3] * 5, "b": [0.3] * 7}, resamples=200)
    assert flat.value == flat.low == flat.high == pytest.approx(0.3)


def test_probability_of_improvement_counts_wins_and_half_ties_per_env():
    assert probability_of_improvement({"e": [1, 2, 3]}, {"e": [1, 2, 3]}) == pytest.approx(0.5)
    assert probability_of_improvement({"e": [5, 6], "f": [0, 0]}, {"e": [1, 2], "f": [1, 1]}) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="envs differ"):
        probability_of_improvement({"e": [1.0]}, {"f": [1.0]})


def test_the_performance_profile_falls_from_every_run_to_none():
    profile = performance_profile({"a": [0.1, 0.5], "b": [0.9]}, [-np.inf, 0.2, 0.6, np.inf])
    np.testing.assert_allclose(profile, [1.0, 2 / 3, 1 / 3, 0.0])


def _mean_of_means(batch: np.ndarray) -> np.ndarray:
    return batch.mean(axis=(1, 2))


def test_a_pooled_statistic_is_compared_on_jointly_resampled_seeds() -> None:
    from sb3_ertsq.experiment.stats import paired_statistic_difference

    rng = np.random.default_rng(3)
    base = rng.normal(100, 30, size=(12, 8))  # seeds x episodes: the seed's spread is shared by both methods
    shifted = paired_statistic_difference(base - 5.0, base, _mean_of_means)
    assert shifted.mean == pytest.approx(-5.0) and shifted.low == pytest.approx(-5.0) and shifted.high == pytest.approx(-5.0)
    assert shifted.p_value < 0.01 and shifted.better == -1 and shifted.n == 12
    same = paired_statistic_difference(base, base, _mean_of_means)
    assert same.mean == 0.0 and same.p_value == 1.0
    other = base + rng.normal(0, 1, size=base.shape)
    forward, backward = (paired_statistic_difference(a, b, _mean_of_means) for a, b in ((other, base), (base, other)))
    assert forward.mean == pytest.approx(-backward.mean) and forward.p_value == pytest.approx(backward.p_value)
    with pytest.raises(ValueError, match="same shape"):
        paired_statistic_difference(base, base[:5], _mean_of_means)
