"""A sample-based tabular model for Dyna-Q on stochastic envs: the outcomes observed from each (s, a), counted.

Algorithm 1's model keeps the last transition seen from (s, a) (:mod:`~sb3_ertsq.models.dyna_model`): on an env whose
transitions are random (FrozenLake's slippery ice: three outcomes per move) planning then backs up one outcome as if
it were certain, and a different one after every visit. This model keeps, per (s, a), up to ``max_outcomes``
distinct outcomes (s', terminal), how often each was seen and the sum of the rewards seen with it, and planning draws
an outcome in proportion to its count and backs up its mean reward: a sample of the maximum-likelihood model
(Sutton & Barto, 2nd ed., section 8.2: the sample model of a Dyna agent; Kaelbling, Littman & Moore 1996). On a
deterministic env each pair has one outcome and the model plans as the last-seen one does (with mean rewards).

Memory is bounded: when all ``max_outcomes`` slots of a pair are taken, a new outcome takes the slot of the one seen
least often (the first such), so the model keeps the frequent outcomes of a pair with more than ``max_outcomes``.

Planning (steps 5-8 of Algorithm 1) draws a previously observed state uniformly, an action taken there uniformly,
then an outcome with probability count / total (three draws).

===================  ====================  ====================================================================
array                shape, dtype          content
===================  ====================  ====================================================================
``outcomes``         (S, A, K, 2) int64    ``[s, a, k, 0]``: s' of outcome k, -1 for an empty slot;
                                           ``[s, a, k, 1]``: its terminal flag (0/1), 0 for an empty slot
``counts``           (S, A, K) int64       times outcome k of (s, a) was seen; 0 for an empty slot
``reward_sums``      (S, A, K) float64     the sum of the rewards seen with outcome k; 0.0 for an empty slot
``actions``          (S, A + 1) int64      as in the last-seen model: ``[s, 0]`` = n_s, then the actions taken in s
``states``           (S + 1,) int64        as in the last-seen model: ``[0]`` = n, then the observed states
===================  ====================  ====================================================================
"""

from __future__ import annotations

from typing import Any

import numba as nb
import numpy as np
from numba.experimental import structref

from sb3_ertsq.core.rng import randint
from sb3_ertsq.core.structs import StructType, define_struct
from sb3_ertsq.core.validation import check_int
from sb3_ertsq.models.component import ModelComponent
from sb3_ertsq.models.dyna_model import check_visit_lists, empty_visit_lists, record_visit

ARRAY_NAMES = ("outcomes", "counts", "reward_sums", "actions", "states")
# The most outcomes a pair may keep (a FrozenLake move has 3, a Blackjack hit up to 10 card values)
MAX_OUTCOMES = 1024


@structref.register
class SampleModelArraysType(StructType):
    pass


class SampleModelArrays(structref.StructRefProxy):
    """The sample model as compiled code takes it: its five arrays (module docstring) as fields."""


define_struct(SampleModelArrays, SampleModelArraysType, ARRAY_NAMES)


@nb.njit(cache=True, error_model="numpy")
def sample_model_update(model: Any, s: int, a: int, s_next: int, reward: float, terminal: bool) -> bool:
    """Count the outcome (s', terminal) of (s, a) and add its reward (a new outcome takes an empty slot, else the
    least seen one's); returns whether (s, a) was new."""
    outcomes, counts, sums = model.outcomes, model.counts, model.reward_sums
    flag = 1 if terminal else 0
    new_pair = counts[s, a, 0] == 0
    if new_pair:
        record_visit(model.actions, model.states, s, a)
    slot, rarest = -1, 0
    for k in range(counts.shape[2]):
        if counts[s, a, k] == 0:
            slot = k
            break
        if outcomes[s, a, k, 0] == s_next and outcomes[s, a, k, 1] == flag:
            counts[s, a, k] += 1
            sums[s, a, k] += reward
            return new_pair
        if counts[s, a, k] < counts[s, a, rarest]:
            rarest = k
    if slot < 0:
        slot = rarest
    outcomes[s, a, slot, 0] = s_next
    outcomes[s, a, slot, 1] = flag
    counts[s, a, slot] = 1
    sums[s, a, slot] = reward
    return new_pair


@nb.njit(cache=True, error_model="numpy")
def sample_model_sample(model: Any, rng: np.ndarray) -> tuple[int, int, int]:
    """A uniform observed state, a uniform action taken there, then one of its outcomes with probability count /
    total (three draws from ``rng``): (s, a, k). Returns (-1, -1, -1), drawing nothing, while nothing was observed."""
    actions, states, counts = model.actions, model.states, model.counts
    n_states = states[0]
    if n_states == 0:
        return -1, -1, -1
    s = states[1 + randint(rng, n_states)]
    a = actions[s, 1 + randint(rng, actions[s, 0])]
    total = 0
    for k in range(counts.shape[2]):
        total += counts[s, a, k]
    draw = randint(rng, total)
    k = 0
    while draw >= counts[s, a, k]:
        draw -= counts[s, a, k]
        k += 1
    return s, a, k


class SampleModel(ModelComponent):
    """The sample-based tabular model (module docstring): counted outcomes per (s, a), at most ``max_outcomes``.

    :param n_cells: number of discrete states S (Q-table rows, >= 1)
    :param n_actions: number of actions A (>= 1)
    :param max_outcomes: K, the distinct outcomes (s', terminal) kept per (s, a), in [1, 1024]
    """

    ARRAY_NAMES = ARRAY_NAMES
    struct_class = SampleModelArrays
    description = "sample model"
    outcomes: np.ndarray
    counts: np.ndarray
    reward_sums: np.ndarray
    actions: np.ndarray
    states: np.ndarray

    def __init__(self, n_cells: int, n_actions: int, max_outcomes: int = 16) -> None:
        n_cells = check_int("n_cells", n_cells, 1)
        n_actions = check_int("n_actions", n_actions, 1)
        max_outcomes = check_int("max_outcomes", max_outcomes, 1, MAX_OUTCOMES)
        self.outcomes = np.zeros((n_cells, n_actions, max_outcomes, 2), dtype=np.int64)
        self.outcomes[..., 0] = -1
        self.counts = np.zeros((n_cells, n_actions, max_outcomes), dtype=np.int64)
        self.reward_sums = np.zeros((n_cells, n_actions, max_outcomes), dtype=np.float64)
        self.actions, self.states = empty_visit_lists(n_cells, n_actions)

    @classmethod
    def array_bytes(cls, **config: Any) -> int:
        s, a, k = int(config["n_cells"]), int(config["n_actions"]), int(config.get("max_outcomes", 16))
        return 8 * (s * a * k * 4 + s * (a + 1) + s + 1)

    @property
    def config(self) -> dict[str, Any]:
        return {"n_cells": self.n_cells, "n_actions": self.n_actions, "max_outcomes": self.max_outcomes}

    @property
    def n_cells(self) -> int:
        return int(self.counts.shape[0])

    @property
    def n_actions(self) -> int:
        return int(self.counts.shape[1])

    @property
    def max_outcomes(self) -> int:
        return int(self.counts.shape[2])

    @property
    def n_observed_pairs(self) -> int:
        return int(self.actions[:, 0].sum())

    def validate(self) -> None:
        """Raise ValueError unless the arrays hold a consistent model."""
        counts, outcomes = self.counts, self.outcomes
        filled = counts > 0
        if np.any(counts < 0):
            raise ValueError("counts must be >= 0")
        # slots fill in order: no filled slot after an empty one (so a pair is observed when its first slot is)
        if np.any(filled[:, :, 1:] & ~filled[:, :, :-1]):
            s, a, _ = np.argwhere(filled[:, :, 1:] & ~filled[:, :, :-1])[0]
            raise ValueError(f"the outcomes of ({s}, {a}) must fill their slots in order")
        check_visit_lists(self.actions, self.states, filled[:, :, 0])
        next_cells, terminal = outcomes[..., 0], outcomes[..., 1]
        if np.any(filled != (next_cells >= 0)) or np.any(next_cells >= self.n_cells) or np.any(next_cells < -1):
            raise ValueError(f"next cells must be in [0, {self.n_cells}) exactly for the counted outcomes, else -1")
        if np.any((terminal != 0) & (terminal != 1)) or np.any(terminal[~filled] != 0):
            raise ValueError("terminal flags must be 0 or 1, and 0 for empty slots")
        if not np.all(np.isfinite(self.reward_sums[filled])) or np.any(self.reward_sums[~filled] != 0.0):
            raise ValueError("reward sums must be finite for counted outcomes and 0.0 for empty slots")
        codes = np.where(filled, next_cells * 2 + terminal, -1 - np.arange(self.max_outcomes))
        if np.any(np.sort(codes, axis=2)[:, :, 1:] == np.sort(codes, axis=2)[:, :, :-1]):
            raise ValueError("the outcomes of a pair must be distinct (s', terminal)")

    def update(self, s: int, a: int, s_next: int, reward: float, terminal: bool) -> bool:
        """Count the outcome (s', reward, terminal) of (s, a); returns whether (s, a) was new."""
        s = check_int("s", s, 0, self.n_cells - 1)
        a = check_int("a", a, 0, self.n_actions - 1)
        s_next = check_int("s_next", s_next, 0, self.n_cells - 1)
        reward = float(reward)
        if not np.isfinite(reward):
            raise ValueError(f"reward must be finite, got {reward}")
        return bool(sample_model_update(self.struct(), s, a, s_next, reward, bool(terminal)))

    def distribution(self, s: int, a: int) -> list[tuple[int, bool, float, float]]:
        """The outcomes of (s, a): (s', terminal, probability, mean reward) each, most frequent first."""
        s = check_int("s", s, 0, self.n_cells - 1)
        a = check_int("a", a, 0, self.n_actions - 1)
        counts = self.counts[s, a]
        total = int(counts.sum())
        rows = [
            (int(self.outcomes[s, a, k, 0]), bool(self.outcomes[s, a, k, 1]), counts[k] / total,
             float(self.reward_sums[s, a, k] / counts[k]))
            for k in np.flatnonzero(counts)
        ]  # fmt: skip
        return sorted(rows, key=lambda row: -row[2])

    def __repr__(self) -> str:
        return (
            f"SampleModel(n_cells={self.n_cells}, n_actions={self.n_actions}, max_outcomes={self.max_outcomes}, "
            f"observed_pairs={self.n_observed_pairs})"
        )
