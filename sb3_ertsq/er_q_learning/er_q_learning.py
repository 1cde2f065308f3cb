from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import numba as nb
import numpy as np
import torch as th
from stable_baselines3.common.type_aliases import GymEnv

from sb3_ertsq.common.env_util import Bounds
from sb3_ertsq.common.experience_table import ARRAY_NAMES, REPLACEMENT_RULES, ExperienceTable, table_add, table_replay
from sb3_ertsq.common.kernels import STAT_PLANNING_TD, STAT_PLANNING_UPDATES, advance, epsilon_greedy, real_updates
from sb3_ertsq.common.policies import TabularPolicy
from sb3_ertsq.common.tabular import TabularAlgorithm
from sb3_ertsq.common.validation import check_choice, check_int

SelfERQLearning = TypeVar("SelfERQLearning", bound="ERQLearning")


@nb.njit(cache=True, error_model="numpy")
def er_q_learning_step(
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
    table_rewards: np.ndarray,
    heap: np.ndarray,
    counters: np.ndarray,
    planning_steps: int,
    learning_rate: float,
    gamma: float,
    exploration_rate: float,
) -> None:
    # eq. 3 on the real transition
    real_updates(q, cell, actions, rewards, next_cell, terminated, learning_rate, gamma, stats)
    for k in range(cell.shape[0]):
        # store the experience; a full table drops by time or by reward [18]
        table_add(transitions, table_rewards, heap, counters, cell[k], actions[k], next_cell[k], rewards[k], terminated[k])
        # N replayed eq. 3 updates from uniformly drawn stored experiences
        stats[STAT_PLANNING_TD] += table_replay(
            q, transitions, table_rewards, counters, planning_steps, learning_rate, gamma, rng
        )
        stats[STAT_PLANNING_UPDATES] += planning_steps
    advance(state, cell, reset_state, reset_cell)
    epsilon_greedy(q, cell, exploration_rate, rng, actions)


class ERQLearning(TabularAlgorithm):
    """Q-learning with experience replay (Pieters & Wiering 2016, the paper's ref. [18]) on the discretized table.

    Each real experience (s, a, s', r) enters a table of ``buffer_size`` experiences; when it is full,
    ``replacement="time"`` drops the oldest and ``replacement="reward"`` compares the stored experience of lowest reward
    with the new one and keeps the one of larger reward (a tie keeps the stored one). After each real step, N replayed
    eq. 3 updates use uniformly drawn stored experiences. The defaults are generic; the paper's settings per env
    (Tables I and III) are in ``scripts/hyperparams/erqlearning.yml``.

    :param policy: the policy class or alias (only ``"TabularPolicy"``); an env id or env may come first instead
    :param env: the env id, gymnasium env or VecEnv to learn from
    :param learning_rate: β, in (0, 1]
    :param gamma: γ, in [0, 1]
    :param exploration_rate: ε, in [0, 1]
    :param planning_steps: N, replayed updates per real step (>= 0)
    :param buffer_size: the number of experiences the table keeps (>= 1)
    :param replacement: ``"time"`` (drop the oldest) or ``"reward"`` (drop the lowest reward)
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
        buffer_size: int = 10_000,
        replacement: str = "time",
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
        self.buffer_size = check_int("buffer_size", buffer_size, 1)
        self.replacement = check_choice("replacement", replacement, REPLACEMENT_RULES)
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
        table = ExperienceTable(self.buffer_size, self.replacement)
        for name, array in zip(ARRAY_NAMES, table.arrays(), strict=True):
            self.learner_state.add(f"table_{name}", array)

    @property
    def experience_table(self) -> ExperienceTable:
        """The experience table, for introspection (its arrays are live views of this algorithm's buffers)."""
        transitions, rewards, heap, counters = (self._array(f"table_{name}") for name in ARRAY_NAMES)
        return ExperienceTable.from_arrays(
            transitions, rewards, heap, counters, n_cells=self.grid.n_cells, n_actions=self.n_actions
        )

    def _learner_state_problems(self) -> list[str]:
        try:
            table = self.experience_table
        except (ValueError, TypeError) as error:
            return [f"the experience table is inconsistent: {error}"]
        if table.replacement != self.replacement:
            return [f"the experience table uses replacement {table.replacement!r}, the model {self.replacement!r}"]
        return []

    def _step_kernel(self) -> tuple[Callable[..., None], tuple[Any, ...]]:
        table_arrays = tuple(self._array(f"table_{name}") for name in ARRAY_NAMES)
        return er_q_learning_step, (
            *table_arrays,
            self.planning_steps,
            self.beta,
            self.gamma,  # type: ignore[arg-type]
            self.exploration_rate,
        )
