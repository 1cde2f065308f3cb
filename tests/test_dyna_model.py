"""The tabular Dyna-Q model (paper Algorithm 1): last-seen model, planning draws, value propagation, save arrays."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numba as nb
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_ertsq.core.rng import randint, seed_state
from sb3_ertsq.dyna_q.dyna_q import model_backup, model_plan
from sb3_ertsq.models.dyna_model import DynaModel, model_sample, model_update

N_CELLS, N_ACTIONS = 5, 3

transitions = st.lists(
    st.tuples(
        st.integers(0, N_CELLS - 1),
        st.integers(0, N_ACTIONS - 1),
        st.integers(0, N_CELLS - 1),
        st.sampled_from([-1.0, 0.0, 0.25, 3.0]),
        st.booleans(),
    ),
    max_size=40,
)


@settings(max_examples=200, deadline=None)
@given(observed=transitions)
def test_model_is_last_observed_transition(observed: list) -> None:
    """Model(s, a) is the last transition observed from (s, a); states and actions are listed in first-seen order."""
    model = DynaModel(N_CELLS, N_ACTIONS)
    last: dict[tuple[int, int], tuple[int, float, bool]] = {}
    for s, a, s_next, r, terminal in observed:
        assert model.update(s, a, s_next, r, terminal) == ((s, a) not in last)
        last[(s, a)] = (s_next, r, terminal)
    for s in range(N_CELLS):
        for a in range(N_ACTIONS):
            if (s, a) in last:
                assert model.predict(s, a) == last[(s, a)]
            else:
                with pytest.raises(ValueError, match="not been observed"):
                    model.predict(s, a)
    first_states = list(dict.fromkeys(s for s, *_ in observed))
    assert model.observed_states().tolist() == first_states
    for s in range(N_CELLS):
        assert model.observed_actions(s).tolist() == list(dict.fromkeys(a for t, a, *_ in observed if t == s))
    assert model.n_observed_pairs == len(last)
    DynaModel.from_arrays(model.arrays(), **model.config)


def _lopsided_model() -> DynaModel:
    """State 0 with all 4 actions taken, state 2 with one, the others never visited."""
    model = DynaModel(4, 4)
    for a in (3, 0, 2, 1):
        model.update(0, a, 1, 0.0, False)
    model.update(2, 1, 3, 1.0, True)
    return model


def test_planning_draws_all_and_only_observed_pairs() -> None:
    """model_sample returns only observed (s, a) pairs and, over enough draws, every one of them."""
    model = _lopsided_model()
    rng = seed_state(1)
    drawn = {model_sample(model.struct(), rng) for _ in range(2000)}
    assert drawn == {(0, 0), (0, 1), (0, 2), (0, 3), (2, 1)}


def test_planning_draw_is_uniform_over_states_then_actions() -> None:
    """Steps 5-6 draw a state uniformly, then one of its actions: (2, 1) has frequency 1/2, not 1/5 as over pairs."""
    model = _lopsided_model()
    rng = seed_state(2)
    n = 40_000
    counts: dict[tuple[int, int], int] = {}
    for _ in range(n):
        pair = model_sample(model.struct(), rng)
        counts[pair] = counts.get(pair, 0) + 1
    # uniform over states then actions: 1/2 for (2, 1), 1/8 for each (0, a); binomial sd below 0.0025
    assert abs(counts[(2, 1)] / n - 0.5) < 0.01
    for a in range(4):
        assert abs(counts[(0, a)] / n - 0.125) < 0.01


def test_empty_model_plans_nothing() -> None:
    """With nothing observed, sampling gives (-1, -1) and planning leaves Q and the rng untouched."""
    model = DynaModel(3, 2)
    rng = seed_state(0)
    before = rng.copy()
    q = np.ones((3, 2))
    assert model_sample(model.struct(), rng) == (-1, -1)
    assert model_plan(q, model.struct(), 10, 0.5, 0.9, rng) == 0.0
    assert np.array_equal(rng, before) and np.all(q == 1.0)


def test_plan_is_sample_then_eq3_backup() -> None:
    """model_plan performs the eq. 3 updates of the pairs model_sample draws from the same rng, bit for bit."""
    model = _lopsided_model()
    model.update(0, 2, 2, -0.5, False)
    rng = seed_state(9)
    q = np.random.default_rng(1).normal(size=(4, 4))
    q_reference, rng_reference = q.copy(), rng.copy()
    total = model_plan(q, model.struct(), 30, 0.4, 0.7, rng)
    expected_total = 0.0
    for _ in range(30):
        s, a = model_sample(model.struct(), rng_reference)
        s_next, r, terminal = model.predict(s, a)
        # eq. 3 by hand
        td_error = r + (0.0 if terminal else 0.7 * q_reference[s_next].max()) - q_reference[s, a]
        q_reference[s, a] += 0.4 * td_error
        expected_total += abs(td_error)
    assert np.array_equal(q, q_reference) and np.array_equal(rng, rng_reference)
    assert total == pytest.approx(expected_total, rel=1e-12)


def _chain(k: int) -> DynaModel:
    """States 0..k, one action moving right; reward 1 and termination on entering k, reward 0 before."""
    model = DynaModel(k + 1, 1)
    for s in range(k):
        model.update(s, 0, s + 1, 1.0 if s == k - 1 else 0.0, s == k - 1)
    return model


def _discounts(gamma: float, k: int) -> np.ndarray:
    """Q*(s, 0) = gamma^(k-1-s) on the chain, by the same repeated products eq. 3 computes with learning_rate 1."""
    values = np.zeros(k + 1)
    value = 1.0
    for s in range(k - 1, -1, -1):
        values[s] = value
        value = gamma * value
    return values


@pytest.mark.parametrize("gamma", [0.5, 0.9])
def test_planning_converges_to_discounted_chain_values(gamma: float) -> None:
    """From Q = 0 with learning_rate 1, planning only ever sets Q(s) to gamma^(k-1-s), and reaches it for every state."""
    k = 8
    model, q, rng = _chain(k), np.zeros((k + 1, 1)), seed_state(4)
    expected = _discounts(gamma, k)
    if gamma == 0.5:
        assert np.array_equal(expected[:k], 0.5 ** np.arange(k - 1, -1, -1))
    for _ in range(10_000):
        model_plan(q, model.struct(), 1, 1.0, gamma, rng)
        # each update copies r + gamma Q(s+1) exactly: a value is 0 until its successor is right, then right for good
        assert np.all((q[:, 0] == 0.0) | (q[:, 0] == expected))
        if np.array_equal(q[:, 0], expected):
            break
    assert np.array_equal(q[:, 0], expected)
    assert model_plan(q, model.struct(), 50, 1.0, gamma, rng) == 0.0


@pytest.mark.parametrize("n_sweeps", [0, 1, 3, 7])
def test_n_forward_sweeps_propagate_value_n_states_back(n_sweeps: int) -> None:
    """N planning sweeps over the observed pairs in first-seen order (0 to k-1) give exactly the last N states gamma^j."""
    k, gamma = 7, 0.9
    model, q = _chain(k), np.zeros((k + 1, 1))
    for _ in range(n_sweeps):
        for s in model.observed_states():
            model_backup(q, model.struct(), s, 0, 1.0, gamma)
    expected = _discounts(gamma, k)
    expected[: k - n_sweeps] = 0.0
    assert np.array_equal(q[:, 0], expected)


@nb.njit  # not cached: a cached caller would keep a mutated callee's old code (the mutation check)
def _kernel(q: np.ndarray, model: Any, rng: np.ndarray, n_steps: int) -> float:
    total = 0.0
    for _ in range(n_steps):
        s, a = randint(rng, q.shape[0]), randint(rng, q.shape[1])
        model_update(model, s, a, (s + a) % q.shape[0], 1.0 if s == 0 else 0.0, s == 0)
        total += model_plan(q, model, 5, 0.5, 0.9, rng)
        model_sample(model, rng)
    return total


def test_callable_from_njit_and_round_trip() -> None:
    """The njit functions compose inside another njit kernel; from_arrays of copies continues bit-identically."""
    model = DynaModel(7, 3)
    q, rng = np.zeros((7, 3)), seed_state(5)
    _kernel(q, model.struct(), rng, 40)
    restored = DynaModel.from_arrays(model.arrays(), **model.config)
    assert restored.n_observed_pairs == model.n_observed_pairs > 0
    q_copy, rng_copy = q.copy(), rng.copy()
    _kernel(q, model.struct(), rng, 30)
    _kernel(q_copy, restored.struct(), rng_copy, 30)
    for original, copy in zip(model.arrays().values(), restored.arrays().values(), strict=True):
        assert np.array_equal(original, copy)
    assert np.array_equal(q, q_copy)


DAMAGE: dict[str, tuple[type[Exception], Callable[[dict], None]]] = {
    "transitions dtype": (TypeError, lambda d: d.update(transitions=d["transitions"].astype(np.int32))),
    "rewards dtype": (TypeError, lambda d: d.update(rewards=d["rewards"].astype(np.float32))),
    "transitions shape": (ValueError, lambda d: d.update(transitions=d["transitions"][:, :, :1].copy())),
    "actions shape": (ValueError, lambda d: d.update(actions=d["actions"][:, :-1].copy())),
    "states shape": (ValueError, lambda d: d.update(states=d["states"][:-1].copy())),
    "not an array": (TypeError, lambda d: d.update(states=d["states"].tolist())),
    "state count too large": (ValueError, lambda d: d["states"].__setitem__(0, 9)),
    "negative state count": (ValueError, lambda d: d["states"].__setitem__(0, -1)),
    "state listed twice": (ValueError, lambda d: d["states"].__setitem__(2, d["states"][1])),
    "stray state after the count": (ValueError, lambda d: d["states"].__setitem__(-1, 3)),
    "visited state not listed": (ValueError, lambda d: d.update(states=np.array([2, 0, 2, -1, -1, -1], dtype=np.int64))),
    "action count too large": (ValueError, lambda d: d["actions"].__setitem__((0, 0), 4)),
    "negative action count": (ValueError, lambda d: d["actions"].__setitem__((0, 0), -1)),
    "action listed twice": (ValueError, lambda d: d["actions"].__setitem__((0, 2), d["actions"][0, 1])),
    "stray action after the count": (ValueError, lambda d: d["actions"].__setitem__((1, 3), 0)),
    "action out of range": (ValueError, lambda d: d["actions"].__setitem__((0, 1), 3)),
    "observed pair without next cell": (ValueError, lambda d: d["transitions"].__setitem__((0, 1, 0), -1)),
    "next cell for unlisted pair": (ValueError, lambda d: d["transitions"].__setitem__((4, 2, 0), 1)),
    "next cell out of range": (ValueError, lambda d: d["transitions"].__setitem__((0, 1, 0), 5)),
    "bad terminal flag": (ValueError, lambda d: d["transitions"].__setitem__((0, 1, 1), 3)),
    "NaN reward": (ValueError, lambda d: d["rewards"].__setitem__((0, 1), np.nan)),
    "reward for unobserved pair": (ValueError, lambda d: d["rewards"].__setitem__((4, 2), 1.0)),
}


@pytest.mark.parametrize("damage", sorted(DAMAGE))
def test_from_arrays_refuses_damaged_arrays(damage: str) -> None:
    """from_arrays refuses each kind of damage with the right exception type."""
    model = DynaModel(N_CELLS, N_ACTIONS)
    for s, a, s_next in [(0, 1, 2), (0, 0, 1), (2, 2, 0), (1, 1, 1)]:
        model.update(s, a, s_next, 0.5, s == 2)
    DynaModel.from_arrays(model.arrays(), **model.config)
    arrays = {name: array.copy() for name, array in model.arrays().items()}
    error, damage_fn = DAMAGE[damage]
    damage_fn(arrays)
    with pytest.raises(error):
        DynaModel.from_arrays(arrays, **model.config)


@pytest.mark.parametrize(
    ("args", "error", "name"),
    [
        ((0, 2), ValueError, "n_cells"),
        ((3, 0), ValueError, "n_actions"),
        ((2.0, 2), TypeError, "n_cells"),
        ((3, None), TypeError, "n_actions"),
    ],
)
def test_constructor_rejects_bad_arguments(args: tuple, error: type[Exception], name: str) -> None:
    """Bad n_cells or n_actions raise an error naming the argument."""
    with pytest.raises(error, match=name):
        DynaModel(*args)


def test_update_rejects_out_of_range_experience() -> None:
    """The Python update refuses cells and actions outside the table and non-finite rewards."""
    model = DynaModel(3, 2)
    with pytest.raises(ValueError, match="s_next"):
        model.update(0, 0, 3, 0.0, False)
    with pytest.raises(ValueError, match="a must be"):
        model.update(0, 2, 0, 0.0, False)
    with pytest.raises(ValueError, match="reward"):
        model.update(0, 0, 0, float("nan"), False)
