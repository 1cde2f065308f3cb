from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numba as nb
import numpy as np
import torch as th
from numba.core.extending import overload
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
    q_update_cells,
    real_updates,
    step_fault,
)
from sb3_ertsq.common.policies import TabularPolicy
from sb3_ertsq.common.schedules import Schedule
from sb3_ertsq.core.borrow import borrowed
from sb3_ertsq.core.faults import NON_FINITE_PLANNING_UPDATE, OK
from sb3_ertsq.core.records import record_dtype
from sb3_ertsq.core.structs import StructType
from sb3_ertsq.core.validation import MAX_PLANNING_STEPS, check_int
from sb3_ertsq.models.component import ModelComponent
from sb3_ertsq.models.dyna_model import DynaModel, DynaModelArraysType, model_sample, model_update
from sb3_ertsq.models.sample_model import (
    MAX_OUTCOMES,
    SampleModel,
    SampleModelArraysType,
    sample_model_sample,
    sample_model_update,
)
from sb3_ertsq.representation.uniform_grid import Bounds

# The hyperparameters dyna_q_step reads (sb3_ertsq.core.records): N, β, γ, ε, λ.
HYPERPARAMETERS = record_dtype({"planning_steps": int, **TABLE_FIELDS})


@structref.register
class DynaQArraysType(StructType):
    pass


class DynaQArrays(structref.StructRefProxy):
    """The fields of one DynaQ step: the step's (``STEP_FIELDS``) and the Dyna model (``model``)."""


define_step_struct(DynaQArrays, DynaQArraysType, ("model",))


@nb.njit(cache=True, error_model="numpy", inline="always")
def model_backup(q: np.ndarray, model: Any, s: int, a: int, learning_rate: float, gamma: float) -> float:
    """Algorithm 1 steps 7-8 for an observed (s, a): the eq. 3 update of ``q`` from Model(s, a); returns the TD error."""
    transitions = model.transitions
    # step 7: (s', r) <- Model(s, a)
    return q_update_cells(q, s, a, model.rewards[s, a], transitions[s, a, 0], transitions[s, a, 1] != 0, learning_rate, gamma)


@nb.njit(cache=True, error_model="numpy")
def model_plan(q: np.ndarray, model: Any, n_updates: int, learning_rate: float, gamma: float, rng: np.ndarray) -> float:
    """Algorithm 1 steps 5-8 repeated ``n_updates`` times; returns the sum of |TD errors|.

    Draws exactly as :func:`~sb3_ertsq.models.dyna_model.model_sample` (two draws per update); a model with nothing
    observed does nothing and returns 0.0. Returns NaN, at once, when an update would make Q non-finite (that update
    is not applied).
    """
    total = 0.0
    if model.states[0] == 0:
        return total
    for _ in range(n_updates):
        s, a = model_sample(model, rng)
        td_error = model_backup(q, model, s, a, learning_rate, gamma)
        if td_error != td_error:
            # an update that would make Q non-finite: refused, and planning stops
            return math.nan
        total += abs(td_error)
    return total


@nb.njit(cache=True, error_model="numpy")
def sample_model_plan(q: np.ndarray, model: Any, n_updates: int, learning_rate: float, gamma: float, rng: np.ndarray) -> float:
    """Steps 5-8 from the sample model: each update backs up an outcome drawn by its count, with its mean reward
    (:func:`~sb3_ertsq.models.sample_model.sample_model_sample`: three draws); as :func:`model_plan` otherwise."""
    total = 0.0
    if model.states[0] == 0:
        return total
    for _ in range(n_updates):
        s, a, k = sample_model_sample(model, rng)
        outcome = model.outcomes[s, a, k]
        reward = model.reward_sums[s, a, k] / model.counts[s, a, k]
        td_error = q_update_cells(q, s, a, reward, outcome[0], outcome[1] != 0, learning_rate, gamma)
        if td_error != td_error:
            return math.nan
        total += abs(td_error)
    return total


# The model seam of Dyna-Q's step: observe (step 4) and plan (steps 5-8) for the model the algorithm was given, the
# last-seen one of Algorithm 1 or the sample model (``transition_model``).
def observe(model: Any, s: int, a: int, s_next: int, reward: float, terminal: bool) -> None:
    """Step 4 on ``model`` (compiled code only)."""
    raise NotImplementedError("observe runs in compiled code only")


def plan(q: np.ndarray, model: Any, n_updates: int, learning_rate: float, gamma: float, rng: np.ndarray) -> float:
    """Steps 5-8 on ``model``; the sum of |TD errors|, or NaN (compiled code only)."""
    raise NotImplementedError("plan runs in compiled code only")


@overload(observe, inline="always")
def _observe(model: Any, s: Any, a: Any, s_next: Any, reward: Any, terminal: Any) -> Any:
    if isinstance(model, DynaModelArraysType):
        update = model_update
    elif isinstance(model, SampleModelArraysType):
        update = sample_model_update
    else:
        return None

    def impl(model: Any, s: Any, a: Any, s_next: Any, reward: Any, terminal: Any) -> Any:
        update(model, s, a, s_next, reward, terminal)

    return impl


@overload(plan, inline="always")
def _plan(q: Any, model: Any, n_updates: Any, learning_rate: Any, gamma: Any, rng: Any) -> Any:
    if isinstance(model, DynaModelArraysType):
        planner = model_plan
    elif isinstance(model, SampleModelArraysType):
        planner = sample_model_plan
    else:
        return None

    def impl(q: Any, model: Any, n_updates: Any, learning_rate: Any, gamma: Any, rng: Any) -> Any:
        return planner(q, model, n_updates, learning_rate, gamma, rng)

    return impl


@nb.njit(cache=True, error_model="numpy")
def dyna_q_step(a: Any) -> int:
    """One real step of Dyna-Q (Algorithm 1) over ``a`` (:class:`DynaQArrays`); returns a fault code or 0."""
    a = borrowed(a)  # nothing below counts references (sb3_ertsq.core.borrow)
    h = a.hyperparameters[0]
    fault = step_fault(a, h)
    if fault:
        return fault
    # Algorithm 1, step 3: eq. 3 on the real transition
    real_updates(a, h)
    q, rng, stats = a.q, a.rng, a.stats
    for k in range(a.cell.shape[0]):
        # step 4: Model(s_t, a_t) <- (s_{t+1}, r_{t+1}, terminal)
        observe(a.model, a.cell[k], a.actions[k], a.next_cell[k], a.rewards[k], a.terminated[k])
        # steps 5-8: N planning updates from observed states and the actions taken there
        td_sum = plan(q, a.model, h.planning_steps, h.learning_rate, h.gamma, rng)
        if not math.isfinite(td_sum):
            return NON_FINITE_PLANNING_UPDATE
        stats[STAT_PLANNING_TD] += td_sum
        stats[STAT_PLANNING_UPDATES] += h.planning_steps
    next_actions(a, h)
    return OK


chunk_step(DynaQArrays, dyna_q_step)


# transition_model -> the model component
TRANSITION_MODELS: dict[str, type[ModelComponent]] = {"last": DynaModel, "sample": SampleModel}


class DynaQ(TabularAlgorithm):
    """Dyna-Q (Sutton 1990) on the discretized table — the paper's Algorithm 1.

    After each real eq. 3 update, the model records Model(s_t, a_t) <- (s_{t+1}, r_{t+1}, terminal) — the last transition
    seen (Algorithm 1 is deterministic; docs/paper-notes.md) — and N planning updates follow, each from a uniformly
    drawn previously observed state and a uniformly drawn action previously taken there. The defaults are the
    library's defaults, the same for every algorithm (docs/algorithms.md); the paper's settings per env (Tables I
    and III) are ``paper_hyperparams("dynaq", env_id)`` of :mod:`sb3_ertsq.experiment`, from
    ``sb3_ertsq/hyperparams/dynaq.yml``.

    :param policy: the policy class or alias (only ``"TabularPolicy"``); an env id or env may come first instead
    :param env: the env id, gymnasium env or VecEnv to learn from
    :param learning_rate: β, in (0, 1], or an SB3 schedule (a callable of the progress remaining)
    :param gamma: γ, in [0, 1]
    :param exploration_rate: ε, in [0, 1], or an SB3 schedule
    :param exploration_fraction: with a value, ε follows DQN's linear schedule from ``exploration_initial_eps`` to
        ``exploration_final_eps`` over this fraction of learning (None: ``exploration_rate`` throughout)
    :param exploration_initial_eps: ε at the start of DQN's schedule
    :param exploration_final_eps: ε at the end of DQN's schedule (None: ``exploration_rate``)
    :param planning_steps: N, planning updates per real step, in [0, 100000]
    :param transition_model: ``"last"``, the paper's last-seen model (Algorithm 1: Model(s, a) is the last transition
        seen), or ``"sample"``, the counted outcomes of each (s, a), planning drawing one by its count with its mean
        reward (:class:`~sb3_ertsq.models.sample_model.SampleModel`): for envs whose transitions are random (FrozenLake's ice)
    :param max_outcomes: with ``"sample"``, the distinct outcomes (s', terminal) kept per (s, a), in [1, 1024] (when
        all are taken a new one replaces the rarest)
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

    step_struct = DynaQArrays
    # its tabular model holds the cells of transitions, not their states: Q on the grid alone
    q_representations = ("grid",)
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
        transition_model: str = "last",
        max_outcomes: int = 16,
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
        if transition_model not in TRANSITION_MODELS:
            raise ValueError(f"transition_model must be one of {sorted(TRANSITION_MODELS)}, got {transition_model!r}")
        self.transition_model = transition_model
        self.max_outcomes = check_int("max_outcomes", max_outcomes, 1, MAX_OUTCOMES)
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
        if self.transition_model == "sample":
            return {"model": f"the sample model ({self.max_outcomes} outcomes per Q-table entry, {self.grid.n_cells} cells)"}
        return {"model": f"the Dyna model (one entry per Q-table entry, {self.grid.n_cells} cells)"}

    def _component_specs(self) -> dict[str, tuple[type[ModelComponent], dict[str, Any]]]:
        config: dict[str, Any] = {"n_cells": self.grid.n_cells, "n_actions": self.n_actions}
        if self.transition_model == "sample":
            return {"model": (SampleModel, {**config, "max_outcomes": self.max_outcomes})}
        return {"model": (DynaModel, config)}

    @property
    def dyna_model(self) -> DynaModel | SampleModel:
        """The Dyna model (``transition_model``'s kind), a view of this algorithm's live buffers (for introspection)."""
        kind = SampleModel if self.transition_model == "sample" else DynaModel
        return self._component("model", kind)  # type: ignore[return-value]

    def _step_kernel(self) -> Callable[..., int]:
        return dyna_q_step

    def _hyperparameters(self) -> dict[str, Any]:
        return {"planning_steps": self.planning_steps, **super()._hyperparameters()}
