from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import numba as nb
import numpy as np
import torch as th
from stable_baselines3.common.type_aliases import GymEnv

from sb3_ertsq.common.dyna_model import ARRAY_NAMES, DynaModel, model_plan, model_update
from sb3_ertsq.common.env_util import Bounds
from sb3_ertsq.common.kernels import STAT_PLANNING_TD, STAT_PLANNING_UPDATES, advance, epsilon_greedy, real_updates
from sb3_ertsq.common.policies import TabularPolicy
from sb3_ertsq.common.tabular import TabularAlgorithm
from sb3_ertsq.common.validation import check_int

SelfDynaQ = TypeVar("SelfDynaQ", bound="DynaQ")


@nb.njit(cache=True, error_model="numpy")
def dyna_q_step(
    q: np.ndarray,
    rng: np.ndarray,
    stats: np.ndarray,
    state: np.ndarray,
    cell: np.ndarray,
    actions: np.ndarray,
    next_state: np.ndarray,
    next_cell: np.ndarray,
    reset_state: np.ndarray,
    reset_cell: np.ndarray,
    rewards: np.ndarray,
    terminated: np.ndarray,
    transitions: np.ndarray,
    model_rewards: np.ndarray,
    model_actions: np.ndarray,
    model_states: np.ndarray,
    planning_steps: int,
    learning_rate: float,
    gamma: float,
    exploration_rate: float,
) -> None:
    # Algorithm 1, step 3: eq. 3 on the real transition
    real_updates(q, cell, actions, rewards, next_cell, terminated, learning_rate, gamma, stats)
    for k in range(cell.shape[0]):
        # step 4: Model(s_t, a_t) <- (s_{t+1}, r_{t+1}, terminal)
        model_update(
            transitions,
            model_rewards,
            model_actions,
            model_states,
            cell[k],
            actions[k],
            next_cell[k],
            rewards[k],
            terminated[k],
        )
        # steps 5-8: N planning updates from observed states and the actions taken there
        stats[STAT_PLANNING_TD] += model_plan(
            q, transitions, model_rewards, model_actions, model_states, planning_steps, learning_rate, gamma, rng
        )
        stats[STAT_PLANNING_UPDATES] += planning_steps
    advance(state, cell, reset_state, reset_cell)
    epsilon_greedy(q, cell, exploration_rate, rng, actions)


class DynaQ(TabularAlgorithm):
    """Dyna-Q (Sutton 1990) on the discretized table — the paper's Algorithm 1.

    After each real eq. 3 update, the model records Model(s_t, a_t) <- (s_{t+1}, r_{t+1}, terminal) — the last transition
    seen (Algorithm 1 is deterministic; docs/paper-notes.md) — and N planning updates follow, each from a uniformly
    drawn previously observed state and a uniformly drawn action previously taken there. The defaults are generic;
    the paper's settings per env (Tables I and III) are in ``scripts/hyperparams/dynaq.yml``.

    :param policy: the policy class or alias (only ``"TabularPolicy"``); an env id or env may come first instead
    :param env: the env id, gymnasium env or VecEnv to learn from
    :param learning_rate: β, in (0, 1]
    :param gamma: γ, in [0, 1]
    :param exploration_rate: ε, in [0, 1]
    :param planning_steps: N, planning updates per real step (>= 0)
    :param bins: cells per state dimension of discrete(·); None uses the env's ``default_bins``, else 10
    :param bounds: ``(low, high)`` of the grid, overriding the observation bounds
    :param initial_q_value: the value every Q(s, a) starts from
    :param stats_window_size: episodes averaged for the rollout statistics
    :param tensorboard_log: the log folder for TensorBoard (None: no TensorBoard)
    :param policy_kwargs: extra arguments for the policy
    :param verbose: 0 silent, 1 training information, 2 debug
    :param seed: seed of every random draw
    :param device: kept for SB3 compatibility; tables live on the CPU
    :param _init_setup_model: whether to build the tables at construction (False when loading)
    """

    def __init__(
        self,
        policy: str | type[TabularPolicy] | GymEnv = "TabularPolicy",
        env: GymEnv | str | None = None,
        learning_rate: float = 0.1,
        gamma: float = 0.99,
        exploration_rate: float = 0.1,
        planning_steps: int = 5,
        bins: int | Sequence[int] | None = None,
        bounds: Bounds | None = None,
        initial_q_value: float = 0.0,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        self.planning_steps = check_int("planning_steps", planning_steps, 0)
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            gamma=gamma,
            exploration_rate=exploration_rate,
            bins=bins,
            bounds=bounds,
            initial_q_value=initial_q_value,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=_init_setup_model,
        )

    def _setup_learner_state(self) -> None:
        model = DynaModel(self.grid.n_cells, self.n_actions)
        for name, array in zip(ARRAY_NAMES, model.arrays(), strict=True):
            self.learner_state.add(f"model_{name}", array)

    @property
    def dyna_model(self) -> DynaModel:
        """The model, for introspection (its arrays are live views of this algorithm's buffers)."""
        return DynaModel.from_arrays(*(self._array(f"model_{name}") for name in ARRAY_NAMES))

    def _learner_state_problems(self) -> list[str]:
        try:
            self.dyna_model.validate()
        except (ValueError, TypeError) as error:
            return [f"the Dyna model is inconsistent: {error}"]
        return []

    def _step_kernel(self) -> tuple[Callable[..., None], tuple[Any, ...]]:
        model_arrays = tuple(self._array(f"model_{name}") for name in ARRAY_NAMES)
        return dyna_q_step, (
            *model_arrays,
            self.planning_steps,
            self.beta,
            self.gamma,  # type: ignore[arg-type]
            self.exploration_rate,
        )
