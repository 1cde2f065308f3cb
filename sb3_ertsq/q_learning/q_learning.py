from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numba as nb
import torch as th
from numba.experimental import structref
from stable_baselines3.common.type_aliases import GymEnv

from sb3_ertsq.common.base_class import TabularAlgorithm
from sb3_ertsq.common.chunks import chunk_step
from sb3_ertsq.common.kernels import TABLE_FIELDS, define_step_struct, next_actions, real_updates, step_fault
from sb3_ertsq.common.policies import TabularPolicy
from sb3_ertsq.common.schedules import Schedule
from sb3_ertsq.core.borrow import borrowed
from sb3_ertsq.core.faults import OK
from sb3_ertsq.core.records import record_dtype
from sb3_ertsq.core.structs import StructType
from sb3_ertsq.representation.uniform_grid import Bounds

# The hyperparameters q_learning_step reads (sb3_ertsq.core.records): β, γ, ε, λ.
HYPERPARAMETERS = record_dtype(TABLE_FIELDS)


@structref.register
class QLearningArraysType(StructType):
    pass


class QLearningArrays(structref.StructRefProxy):
    """The fields of one QLearning step: the step's only (``STEP_FIELDS``)."""


define_step_struct(QLearningArrays, QLearningArraysType, ())


@nb.njit(cache=True, error_model="numpy")
def q_learning_step(a: Any) -> int:
    """One real step of Q-learning over ``a`` (:class:`QLearningArrays`); returns a fault code or 0."""
    a = borrowed(a)  # nothing below counts references (sb3_ertsq.core.borrow)
    h = a.hyperparameters[0]
    fault = step_fault(a, h)
    if fault:
        return fault
    # eq. 3 on the real transition (Algorithm 2, step 6)
    real_updates(a, h)
    # Algorithm 2, step 2: the next action
    next_actions(a, h)
    return OK


chunk_step(QLearningArrays, q_learning_step)


class QLearning(TabularAlgorithm):
    """Tabular Q-learning (Watkins & Dayan 1992) on a uniform grid discrete(·) — the paper's eq. 3 baseline.

    Q(s_t, a_t) <- (1 - β) Q(s_t, a_t) + β (r + γ max_a' Q(s_{t+1}, a')), acting ε-greedily (ε constant or scheduled).
    The defaults are the library's defaults, the same for every algorithm (docs/algorithms.md); the paper's settings
    per env (Tables I and III) are ``paper_hyperparams("qlearning", env_id)`` of :mod:`sb3_ertsq.experiment`, from
    ``sb3_ertsq/hyperparams/qlearning.yml``.

    :param policy: the policy class or alias (only ``"TabularPolicy"``); an env id or env may come first instead
    :param env: the env id, gymnasium env or VecEnv to learn from
    :param learning_rate: β, in (0, 1], or an SB3 schedule (a callable of the progress remaining)
    :param gamma: γ, in [0, 1]
    :param exploration_rate: ε, in [0, 1], or an SB3 schedule
    :param exploration_fraction: with a value, ε follows DQN's linear schedule from ``exploration_initial_eps`` to
        ``exploration_final_eps`` over this fraction of learning (None: ``exploration_rate`` throughout)
    :param exploration_initial_eps: ε at the start of DQN's schedule
    :param exploration_final_eps: ε at the end of DQN's schedule (None: ``exploration_rate``)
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

    step_struct = QLearningArrays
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

    def _step_kernel(self) -> Callable[..., int]:
        return q_learning_step
