from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numba as nb
import numpy as np
import torch as th
from numba.experimental import structref
from stable_baselines3.common.type_aliases import GymEnv

from sb3_ertsq.common.base_class import TabularAlgorithm
from sb3_ertsq.common.chunks import chunk_step
from sb3_ertsq.common.kernels import (
    STAT_PLANNING_TD,
    STAT_PLANNING_UPDATES,
    TABLE_FIELDS,
    define_step_struct,
    next_actions,
    q_update,
    q_update_cells,
    real_updates,
    step_fault,
)
from sb3_ertsq.common.policies import TabularPolicy
from sb3_ertsq.common.schedules import Schedule
from sb3_ertsq.core.borrow import borrowed
from sb3_ertsq.core.faults import NON_FINITE_PLANNING_UPDATE, OK
from sb3_ertsq.core.records import record_dtype
from sb3_ertsq.core.rng import randint
from sb3_ertsq.core.structs import StructType
from sb3_ertsq.core.validation import MAX_PLANNING_STEPS, check_choice, check_int
from sb3_ertsq.models.component import ModelComponent
from sb3_ertsq.models.experience_table import (
    COL_ACTION,
    COL_NEXT_STATE,
    COL_STATE,
    COL_TERMINAL,
    CTR_SIZE,
    REPLACEMENT_RULES,
    ExperienceTable,
    table_add,
)
from sb3_ertsq.representation.base import reads_points
from sb3_ertsq.representation.uniform_grid import Bounds

# The hyperparameters er_q_learning_step reads (sb3_ertsq.core.records): N, β, γ, ε, λ.
HYPERPARAMETERS = record_dtype({"planning_steps": int, **TABLE_FIELDS})


@structref.register
class ERQLearningArraysType(StructType):
    pass


class ERQLearningArrays(structref.StructRefProxy):
    """The fields of one ERQLearning step: the step's (``STEP_FIELDS``) and the experience table (``table``)."""


# ``table_points`` (M, 2, d): i_t and i_{t+1} of each slot's experience, for a representation that reads Q at
# points (tile coding); (0, 2, d) on the grid, whose updates read the cells alone
define_step_struct(ERQLearningArrays, ERQLearningArraysType, ("table", "table_points"))


@nb.njit(cache=True, error_model="numpy")
def table_replay(
    representation: Any,
    q: np.ndarray,
    table: Any,
    points: np.ndarray,
    n_updates: int,
    learning_rate: float,
    gamma: float,
    rng: np.ndarray,
) -> float:
    """``n_updates`` eq. 3 updates of ``q`` from experiences drawn uniformly with replacement; returns the sum of |TD errors|.

    Each update draws one slot from ``rng`` (as :func:`~sb3_ertsq.models.experience_table.table_sample`); an empty
    table does nothing and returns 0.0. Returns NaN, at once, when an update would make Q non-finite (that update is
    not applied).
    """
    transitions, rewards = table.transitions, table.rewards
    size = table.counters[CTR_SIZE]
    total = 0.0
    if size == 0:
        return total
    for _ in range(n_updates):
        slot = randint(rng, size)
        # eq. 3 on the stored experience; the target is r alone past a terminal state
        s, a, s_next = transitions[slot, COL_STATE], transitions[slot, COL_ACTION], transitions[slot, COL_NEXT_STATE]
        terminal = transitions[slot, COL_TERMINAL] != 0
        if reads_points(representation):
            point, next_point = points[slot, 0], points[slot, 1]
            td_error = q_update(
                representation, q, s, point, a, rewards[slot], s_next, next_point, terminal, learning_rate, gamma
            )
        else:
            td_error = q_update_cells(q, s, a, rewards[slot], s_next, terminal, learning_rate, gamma)
        if td_error != td_error:
            # an update that would make Q non-finite: refused, and replay stops
            return math.nan
        total += abs(td_error)
    return total


@nb.njit(cache=True, error_model="numpy")
def er_q_learning_step(a: Any) -> int:
    """One real step of Q-learning with experience replay over ``a`` (:class:`ERQLearningArrays`); a fault code or 0."""
    a = borrowed(a)  # nothing below counts references (sb3_ertsq.core.borrow)
    h = a.hyperparameters[0]
    fault = step_fault(a, h)
    if fault:
        return fault
    # eq. 3 on the real transition
    real_updates(a, h)
    q, table_points, rng, stats = a.q, a.table_points, a.rng, a.stats
    for k in range(a.cell.shape[0]):
        # store the experience; a full table drops by time or by reward [18]
        slot = table_add(a.table, a.cell[k], a.actions[k], a.next_cell[k], a.rewards[k], a.terminated[k])
        if slot >= 0 and reads_points(a.q_representation):
            for d in range(a.state.shape[1]):
                table_points[slot, 0, d] = a.state[k, d]
                table_points[slot, 1, d] = a.next_state[k, d]
        # N replayed eq. 3 updates from uniformly drawn stored experiences
        td_sum = table_replay(a.q_representation, q, a.table, table_points, h.planning_steps, h.learning_rate, h.gamma, rng)
        if not math.isfinite(td_sum):
            return NON_FINITE_PLANNING_UPDATE
        stats[STAT_PLANNING_TD] += td_sum
        stats[STAT_PLANNING_UPDATES] += h.planning_steps
    next_actions(a, h)
    return OK


chunk_step(ERQLearningArrays, er_q_learning_step)


class ERQLearning(TabularAlgorithm):
    """Q-learning with experience replay (Pieters & Wiering 2016, the paper's ref. [18]) on the discretized table.

    Each real experience (s, a, s', r) enters a table of ``buffer_size`` experiences; when it is full,
    ``replacement="time"`` drops the oldest and ``replacement="reward"`` compares the stored experience of lowest reward
    with the new one and keeps the one of larger reward (a tie keeps the stored one). After each real step, N replayed
    eq. 3 updates use uniformly drawn stored experiences. The defaults are the library's defaults, the same for
    every algorithm (docs/algorithms.md); the paper's settings per env (Tables I and III) are
    ``paper_hyperparams("erqlearning", env_id)`` of :mod:`sb3_ertsq.experiment`, from
    ``sb3_ertsq/hyperparams/erqlearning.yml``.

    :param policy: the policy class or alias (only ``"TabularPolicy"``); an env id or env may come first instead
    :param env: the env id, gymnasium env or VecEnv to learn from
    :param learning_rate: β, in (0, 1], or an SB3 schedule (a callable of the progress remaining)
    :param gamma: γ, in [0, 1]
    :param exploration_rate: ε, in [0, 1], or an SB3 schedule
    :param exploration_fraction: with a value, ε follows DQN's linear schedule from ``exploration_initial_eps`` to
        ``exploration_final_eps`` over this fraction of learning (None: ``exploration_rate`` throughout)
    :param exploration_initial_eps: ε at the start of DQN's schedule
    :param exploration_final_eps: ε at the end of DQN's schedule (None: ``exploration_rate``)
    :param planning_steps: N, replayed updates per real step, in [0, 100000]
    :param buffer_size: the number of experiences the table keeps (>= 1)
    :param replacement: ``"time"`` (drop the oldest) or ``"reward"`` (drop the lowest reward)
    :param bins: cells per state dimension of discrete(·); None uses the env's ``default_bins``, else 10
    :param bounds: ``(low, high)`` of the grid, overriding the observation bounds
    :param initial_q_value: the value every Q(s, a) starts from
    :param trace_decay: λ of Watkins's Q(λ) on the real transitions (replacing traces, cut at exploratory
        actions), in [0, 1); 0 is eq. 3's one-step update (sb3_ertsq.common.traces)
    :param stats_window_size: episodes averaged for the rollout statistics
    :param tensorboard_log: the log folder for TensorBoard (None: no TensorBoard)
    :param policy_kwargs: extra arguments for the policy
    :param verbose: 0 silent, 1 training information, 2 debug
    :param seed: seed of every random draw
    :param device: kept for SB3 compatibility; tables live on the CPU
    :param _init_setup_model: whether to build the tables at construction (False when loading)
    """

    step_struct = ERQLearningArrays
    hyperparameter_record = HYPERPARAMETERS

    def __init__(
        self,
        policy: str | type[TabularPolicy] | GymEnv = "TabularPolicy",
        env: GymEnv | str | None = None,
        learning_rate: float | Schedule = 0.5,
        gamma: float = 0.99,
        exploration_rate: float | Schedule = 0.1,
        exploration_fraction: float | None = None,
        exploration_initial_eps: float = 1.0,
        exploration_final_eps: float | None = None,
        planning_steps: int = 5,
        buffer_size: int = 10_000,
        replacement: str = "time",
        bins: int | Sequence[int] | None = None,
        bounds: Bounds | None = None,
        initial_q_value: float = 0.0,
        trace_decay: float = 0.0,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        self.planning_steps = check_int("planning_steps", planning_steps, 0, MAX_PLANNING_STEPS)
        self.buffer_size = check_int("buffer_size", buffer_size, 1)
        self.replacement = check_choice("replacement", replacement, REPLACEMENT_RULES)
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            gamma=gamma,
            exploration_rate=exploration_rate,
            exploration_fraction=exploration_fraction,
            exploration_initial_eps=exploration_initial_eps,
            exploration_final_eps=exploration_final_eps,
            bins=bins,
            bounds=bounds,
            initial_q_value=initial_q_value,
            trace_decay=trace_decay,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=_init_setup_model,
        )

    def _component_labels(self) -> dict[str, str]:
        return {"table": f"the experience table (buffer_size={self.buffer_size})"}

    def _component_specs(self) -> dict[str, tuple[type[ModelComponent], dict[str, Any]]]:
        config = {"buffer_size": self.buffer_size, "replacement": self.replacement}
        return {"table": (ExperienceTable, {**config, "n_cells": self.grid.n_cells, "n_actions": self.n_actions})}

    def _stores_points(self) -> bool:
        return self.q_representation().reads_points

    def _setup_learner_state(self) -> None:
        # the experiences' states, for a representation that reads Q at them (tile coding); the grid needs none
        if self._stores_points():
            self.learner_state.add("table_points", np.zeros((self.buffer_size, 2, self.grid.n_dims)))

    def _other_array_bytes(self) -> dict[str, int]:
        if not self._stores_points():
            return {}
        return {f"the experiences' states (buffer_size={self.buffer_size} x 2 x d)": 16 * self.buffer_size * self.grid.n_dims}

    def _transient_kernel_arrays(self) -> dict[str, np.ndarray]:
        return {} if self._stores_points() else {"table_points": np.zeros((0, 2, self.grid.n_dims))}

    @property
    def experience_table(self) -> ExperienceTable:
        """The experience table, a view of this algorithm's live buffers (for introspection)."""
        return self._component("table", ExperienceTable)

    def _step_kernel(self) -> Callable[..., int]:
        return er_q_learning_step

    def _hyperparameters(self) -> dict[str, Any]:
        return {"planning_steps": self.planning_steps, **super()._hyperparameters()}
