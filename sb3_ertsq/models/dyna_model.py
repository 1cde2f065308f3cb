"""The tabular model of Dyna-Q (paper Algorithm 1) over the discretized state space.

Model(s, a) <- (s', r, terminal) is the last transition observed from (s, a) (Algorithm 1 step 4: a deterministic,
last-seen model). Planning (steps 5-8) repeats N times: draw a previously observed state uniformly, then an action
previously taken in that state uniformly, read (s', r, terminal) = Model(s, a) and apply the eq. 3 update. The draw
is uniform over observed states first and over their actions second, not uniform over observed pairs.

All state lives in four preallocated arrays (S = n_cells, A = n_actions), so that compiled kernels take them as
arguments and SB3 save/load restores them bit-exactly as torch buffers:

===============  ================  ==========================================================================
array            shape, dtype      content
===============  ================  ==========================================================================
``transitions``  (S, A, 2) int64   ``[s, a, 0]``: s' of Model(s, a), -1 while (s, a) is unobserved (the
                                   observed flag); ``[s, a, 1]``: terminal (0/1), 0 while unobserved
``rewards``      (S, A) float64    r of Model(s, a); 0.0 while unobserved
``actions``      (S, A + 1) int64  ``[s, 0]`` = n_s, the number of distinct actions taken in s;
                                   ``[s, 1:1+n_s]`` those actions in first-taken order; -1 after them
``states``       (S + 1,) int64    ``[0]`` = n, the number of observed states; ``[1:1+n]`` those states in
                                   first-observed order; -1 after them
===============  ================  ==========================================================================

Every operation is an ``@numba.njit`` function over the model's StructRef (:class:`DynaModelArrays`, the four arrays
as fields), callable from other compiled code; :class:`DynaModel` wraps them for construction, validation and
introspection.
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

ARRAY_NAMES = ("transitions", "rewards", "actions", "states")


@structref.register
class DynaModelArraysType(StructType):
    pass


class DynaModelArrays(structref.StructRefProxy):
    """The Dyna model as compiled code takes it: its four arrays (module docstring) as fields."""


define_struct(DynaModelArrays, DynaModelArraysType, ARRAY_NAMES)


@nb.njit(cache=True, error_model="numpy")
def record_visit(actions: np.ndarray, states: np.ndarray, s: int, a: int) -> None:
    """List the newly observed pair (s, a): s among the observed states if new, a among the actions taken in s."""
    n_actions_taken = actions[s, 0]
    if n_actions_taken == 0:
        # first visit of s: append it to the observed states (step 5 draws from them)
        n_states = states[0] + 1
        states[0] = n_states
        states[n_states] = s
    # append a to the actions taken in s (step 6 draws from them)
    actions[s, 0] = n_actions_taken + 1
    actions[s, n_actions_taken + 1] = a


@nb.njit(cache=True, error_model="numpy")
def model_update(model: Any, s: int, a: int, s_next: int, reward: float, terminal: bool) -> bool:
    """Algorithm 1 step 4: Model(s, a) <- (s', r, terminal), overwriting; returns whether (s, a) was new."""
    transitions = model.transitions
    new_pair = transitions[s, a, 0] < 0
    if new_pair:
        record_visit(model.actions, model.states, s, a)
    transitions[s, a, 0] = s_next
    transitions[s, a, 1] = 1 if terminal else 0
    model.rewards[s, a] = reward
    return new_pair


@nb.njit(cache=True, error_model="numpy", inline="always")
def model_sample(model: Any, rng: np.ndarray) -> tuple[int, int]:
    """Algorithm 1 steps 5-6: a uniform observed state, then a uniform action taken there (two draws from ``rng``).

    Returns (-1, -1), drawing nothing, while no transition has been observed.
    """
    actions, states = model.actions, model.states
    n_states = states[0]
    if n_states == 0:
        return -1, -1
    s = states[1 + randint(rng, n_states)]
    a = actions[s, 1 + randint(rng, actions[s, 0])]
    return s, a


def _first_occurrence_list(name: str, row: np.ndarray, bound: int) -> np.ndarray:
    """Check a count-prefixed list ``[n, x_1..x_n, -1...]`` of distinct values in [0, bound); return x_1..x_n."""
    n = int(row[0])
    if not 0 <= n <= row.size - 1:
        raise ValueError(f"{name}: count {n} must be in [0, {row.size - 1}]")
    items, padding = row[1 : 1 + n], row[1 + n :]
    if np.any(items < 0) or np.any(items >= bound) or np.unique(items).size != n:
        raise ValueError(f"{name}: the {n} listed entries must be distinct and in [0, {bound}), got {items.tolist()}")
    if np.any(padding != -1):
        raise ValueError(f"{name}: entries after the {n} listed ones must be -1")
    return items


def empty_visit_lists(n_cells: int, n_actions: int) -> tuple[np.ndarray, np.ndarray]:
    """The lists ``actions`` (S, A + 1) and ``states`` (S + 1,) of a model that has observed nothing."""
    actions = np.full((n_cells, n_actions + 1), -1, dtype=np.int64)
    actions[:, 0] = 0
    states = np.full(n_cells + 1, -1, dtype=np.int64)
    states[0] = 0
    return actions, states


def listed_pairs(actions: np.ndarray, n_cells: int, n_actions: int) -> np.ndarray:
    """Check every count-prefixed row of ``actions`` (vectorized); return the (S, A) bool mask of listed pairs."""
    counts, items = actions[:, 0], actions[:, 1:]
    if np.any((counts < 0) | (counts > n_actions)):
        s = int(np.argmax((counts < 0) | (counts > n_actions)))
        raise ValueError(f"actions[{s}, 0]: count {counts[s]} must be in [0, {n_actions}]")
    listed = np.arange(n_actions)[None, :] < counts[:, None]
    if np.any(items[~listed] != -1):
        s = int(np.argwhere(~listed & (items != -1))[0, 0])
        raise ValueError(f"actions[{s}]: entries after the {counts[s]} listed ones must be -1")
    rows, taken = np.nonzero(listed)[0], items[listed]
    if np.any((taken < 0) | (taken >= n_actions)):
        s = int(rows[np.argmax((taken < 0) | (taken >= n_actions))])
        raise ValueError(f"actions[{s}]: listed actions must be in [0, {n_actions}), got {actions[s].tolist()}")
    hits = np.zeros((n_cells, n_actions), dtype=np.int64)
    np.add.at(hits, (rows, taken), 1)
    if np.any(hits > 1):
        s = int(np.argwhere(hits > 1)[0, 0])
        raise ValueError(f"actions[{s}]: listed actions must be distinct, got {actions[s].tolist()}")
    return hits == 1


def check_visit_lists(actions: np.ndarray, states: np.ndarray, observed: np.ndarray) -> None:
    """Raise ValueError unless the lists ``actions`` and ``states`` hold exactly the pairs of ``observed`` (S, A) and
    their states."""
    n_cells, n_actions = observed.shape
    listed = listed_pairs(actions, n_cells, n_actions)
    if np.any(listed != observed):
        s = int(np.argwhere(listed != observed)[0, 0])
        raise ValueError(f"actions[{s}] must list exactly the actions observed in state {s}")
    in_list = np.zeros(n_cells, dtype=bool)
    in_list[_first_occurrence_list("states", states, n_cells)] = True
    if np.any(in_list != observed.any(axis=1)):
        s = int(np.argmax(in_list != observed.any(axis=1)))
        raise ValueError(f"state {s} is {'' if in_list[s] else 'not '}in states but has {int(actions[s, 0])} actions")


class DynaModel(ModelComponent):
    """The last-seen tabular model of Dyna-Q (paper Algorithm 1); layout in the module docstring.

    The arrays are public attributes; compiled kernels take :meth:`struct`. The wrapper's own methods are for
    tests, introspection and Python-side use; they call the same compiled functions.

    :param n_cells: number of discrete states S (Q-table rows, >= 1)
    :param n_actions: number of actions A (>= 1)
    """

    ARRAY_NAMES = ARRAY_NAMES
    struct_class = DynaModelArrays
    description = "Dyna model"
    transitions: np.ndarray
    rewards: np.ndarray
    actions: np.ndarray
    states: np.ndarray

    def __init__(self, n_cells: int, n_actions: int) -> None:
        n_cells = check_int("n_cells", n_cells, 1)
        n_actions = check_int("n_actions", n_actions, 1)
        self.transitions = np.zeros((n_cells, n_actions, 2), dtype=np.int64)
        self.transitions[:, :, 0] = -1
        self.rewards = np.zeros((n_cells, n_actions), dtype=np.float64)
        self.actions, self.states = empty_visit_lists(n_cells, n_actions)

    @classmethod
    def array_bytes(cls, **config: Any) -> int:
        s, a = int(config["n_cells"]), int(config["n_actions"])
        return 8 * (s * a * 2 + s * a + s * (a + 1) + s + 1)

    @property
    def config(self) -> dict[str, Any]:
        return {"n_cells": self.n_cells, "n_actions": self.n_actions}

    def validate(self) -> None:
        """Raise ValueError unless the arrays hold a consistent model (see :meth:`from_arrays`)."""
        n_cells = self.n_cells
        observed_states = _first_occurrence_list("states", self.states, n_cells)
        observed = self._observed_pairs()
        visited = observed.any(axis=1)
        listed = np.zeros(n_cells, dtype=bool)
        listed[observed_states] = True
        if np.any(visited != listed):
            s = int(np.argmax(visited != listed))
            raise ValueError(f"state {s} is {'' if listed[s] else 'not '}in states but has {int(self.actions[s, 0])} actions")
        next_cells, terminal = self.transitions[:, :, 0], self.transitions[:, :, 1]
        if np.any(observed != (next_cells >= 0)):
            s, a = np.argwhere(observed != (next_cells >= 0))[0]
            raise ValueError(f"transitions[{s}, {a}, 0] must be >= 0 exactly for the actions listed in actions[{s}]")
        if np.any(next_cells >= n_cells) or np.any(next_cells < -1):
            raise ValueError(f"next cells in transitions[..., 0] must be in [0, {n_cells}) or -1 (unobserved)")
        if np.any((terminal != 0) & (terminal != 1)) or np.any(terminal[~observed] != 0):
            raise ValueError("terminal flags in transitions[..., 1] must be 0 or 1, and 0 for unobserved pairs")
        if not np.all(np.isfinite(self.rewards[observed])) or np.any(self.rewards[~observed] != 0.0):
            raise ValueError("rewards must be finite for observed pairs and 0.0 for unobserved ones")

    def _observed_pairs(self) -> np.ndarray:
        return listed_pairs(self.actions, self.n_cells, self.n_actions)

    @property
    def n_cells(self) -> int:
        return int(self.transitions.shape[0])

    @property
    def n_actions(self) -> int:
        return int(self.transitions.shape[1])

    @property
    def n_observed_states(self) -> int:
        return int(self.states[0])

    @property
    def n_observed_pairs(self) -> int:
        return int(self.actions[:, 0].sum())

    def __repr__(self) -> str:
        return (
            f"DynaModel(n_cells={self.n_cells}, n_actions={self.n_actions}, observed_states={self.n_observed_states}, "
            f"observed_pairs={self.n_observed_pairs})"
        )

    def observed_states(self) -> np.ndarray:
        """The observed states, in first-observed order (a copy)."""
        return self.states[1 : 1 + self.n_observed_states].copy()

    def observed_actions(self, s: int) -> np.ndarray:
        """The actions taken in state ``s``, in first-taken order (a copy)."""
        s = check_int("s", s, 0, self.n_cells - 1)
        return self.actions[s, 1 : 1 + int(self.actions[s, 0])].copy()

    def _check_pair(self, s: int, a: int) -> tuple[int, int]:
        return check_int("s", s, 0, self.n_cells - 1), check_int("a", a, 0, self.n_actions - 1)

    def update(self, s: int, a: int, s_next: int, reward: float, terminal: bool) -> bool:
        """Model(s, a) <- (s', r, terminal); returns whether (s, a) was new (see ``model_update``)."""
        s, a = self._check_pair(s, a)
        s_next = check_int("s_next", s_next, 0, self.n_cells - 1)
        reward = float(reward)
        if not np.isfinite(reward):
            raise ValueError(f"reward must be finite, got {reward}")
        return bool(model_update(self.struct(), s, a, s_next, reward, bool(terminal)))

    def predict(self, s: int, a: int) -> tuple[int, float, bool]:
        """Model(s, a) = (s', r, terminal); ValueError if (s, a) was never observed."""
        s, a = self._check_pair(s, a)
        s_next = int(self.transitions[s, a, 0])
        if s_next < 0:
            raise ValueError(f"(s={s}, a={a}) has not been observed")
        return s_next, float(self.rewards[s, a]), bool(self.transitions[s, a, 1])
