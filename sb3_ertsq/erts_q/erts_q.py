from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import numba as nb
import numpy as np
import torch as th
from stable_baselines3.common.type_aliases import GymEnv

from sb3_ertsq.common.action_selection import select_action_row
from sb3_ertsq.common.discretizer import cell_of
from sb3_ertsq.common.env_util import Bounds
from sb3_ertsq.common.kernels import advance, epsilon_greedy, real_updates_tracking
from sb3_ertsq.common.policies import TabularPolicy
from sb3_ertsq.common.state_memory import state_memory_draw
from sb3_ertsq.common.tree_model import PLAN_COUNT, PLAN_COUNT_A, tree_count_planning, tree_lookup
from sb3_ertsq.common.tree_planning import TreeModelAlgorithm, learn_model, simulated_update
from sb3_ertsq.common.validation import check_real

SelfERTSQ = TypeVar("SelfERTSQ", bound="ERTSQ")


@nb.njit(cache=True, error_model="numpy")
def erts_q_step(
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
    node_int: np.ndarray,
    node_float: np.ndarray,
    leaf_stats: np.ndarray,
    sample_int: np.ndarray,
    sample_float: np.ndarray,
    meta: np.ndarray,
    params: np.ndarray,
    ir_rows: np.ndarray,
    ir_table: np.ndarray,
    ir_meta: np.ndarray,
    low: np.ndarray,
    high: np.ndarray,
    bins: np.ndarray,
    mu: np.ndarray,
    next_point: np.ndarray,
    delta_q: np.ndarray,
    planning_steps: int,
    learning_rate: float,
    gamma: float,
    exploration_rate: float,
    exploration_weight: float,
    unvisited_count: float,
) -> None:
    # Algorithm 2, step 6: eq. 3 on the real transition, keeping |δ| as ΔQ for eq. 13
    real_updates_tracking(q, cell, actions, rewards, next_cell, terminated, learning_rate, gamma, stats, delta_q)
    # steps 4 and 7: i_t into I_R, the transition into the tree model
    learn_model(
        node_int,
        node_float,
        leaf_stats,
        sample_int,
        sample_float,
        meta,
        params,
        ir_rows,
        ir_table,
        ir_meta,
        rng,
        state,
        actions,
        next_state,
        rewards,
        terminated,
    )
    # step 8: Algorithm 4, T planning updates per real step
    for _ in range(planning_steps * state.shape[0]):
        # Algorithm 4, step 2: i_t drawn from I_R
        point = ir_rows[state_memory_draw(ir_meta, rng)]
        leaf = tree_lookup(node_int, node_float, point)
        s = cell_of(point, low, high, bins)
        # step 3: the action selection function, eq. 13
        action = select_action_row(
            delta_q[s], node_int, leaf, PLAN_COUNT_A, node_int[leaf, PLAN_COUNT], exploration_weight, unvisited_count, rng
        )
        tree_count_planning(node_int, leaf, action)
        # steps 4-6
        delta = simulated_update(
            q, leaf_stats, params, leaf, point, s, action, low, high, bins, mu, next_point, learning_rate, gamma, stats
        )
        if delta >= 0.0:
            delta_q[s, action] = delta
    advance(state, cell, reset_state, reset_cell)
    epsilon_greedy(q, cell, exploration_rate, rng, actions)


class ERTSQ(TreeModelAlgorithm):
    """ERTS-Q: experience replay based on a tree structure with Q-learning (Jiang, Hwang & Lin) — Algorithms 2-4.

    Q-learning on discrete(i_t) (eq. 3); a tree model over the continuous states learns the mean state variation and
    reward per leaf and action (section 3.2, Algorithm 3); after each real step, T planning updates start from states
    drawn from I_R, pick the action with the action-selection function of eq. 13, predict i_{t+1} = i_t + μ (eq. 17)
    and apply eq. 3 to the simulated experience. ΔQ of eq. 13 is the magnitude of the pair's latest TD error.
    The defaults are the paper's mountain-car settings (Table I); per env, ``scripts/hyperparams/ertsq.yml`` holds
    Tables I and III.

    :param policy: the policy class or alias (only ``"TabularPolicy"``); an env id or env may come first instead
    :param env: the env id, gymnasium env or VecEnv to learn from
    :param learning_rate: β, in (0, 1]
    :param gamma: γ, in [0, 1]
    :param exploration_rate: ε, in [0, 1]
    :param planning_steps: T (the paper's planning number N), planning updates per real step (>= 0)
    :param sample_threshold: N_th of split condition 1 (N_a > N_th)
    :param state_variance_threshold: σ²_sth of condition 2, in grid cells squared
    :param reward_variance_threshold: σ²_rth of condition 3
    :param exploration_weight: λ of eq. 13, in [0, 1] (eq. 13 says [0, 0.5); Table III uses 0.9)
    :param unvisited_count: ν of eq. 13, standing in for a zero planning count C_Node(i,a), in [0, 1)
    :param split_rule: ``"aom"`` (eq. 7), ``"mor"`` (eq. 19) or ``"uss"`` (eq. 20)
    :param model_memory: the most samples the tree keeps (a FIFO ring; leaf statistics cover the stored ones)
    :param state_memory: the most distinct states I_R keeps (a reservoir sample once full)
    :param max_leaves: the tree stops splitting at this many leaves
    :param bins: cells per state dimension of discrete(·); None uses the env's ``default_bins``, else 10
    :param bounds: ``(low, high)`` of the grid and of the tree's root, overriding the observation bounds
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
        learning_rate: float = 0.7,
        gamma: float = 0.8,
        exploration_rate: float = 0.05,
        planning_steps: int = 5,
        sample_threshold: int = 10,
        state_variance_threshold: float = 0.032411465,
        reward_variance_threshold: float = 0.01,
        exploration_weight: float = 0.3,
        unvisited_count: float = 0.5,
        split_rule: str = "aom",
        model_memory: int = 50_000,
        state_memory: int = 100_000,
        max_leaves: int = 4096,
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
        self.exploration_weight = check_real("exploration_weight", exploration_weight, 0.0, 1.0)
        self.unvisited_count = check_real("unvisited_count", unvisited_count, 0.0, 1.0, high_open=True)
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            gamma=gamma,
            exploration_rate=exploration_rate,
            planning_steps=planning_steps,
            sample_threshold=sample_threshold,
            state_variance_threshold=state_variance_threshold,
            reward_variance_threshold=reward_variance_threshold,
            split_rule=split_rule,
            model_memory=model_memory,
            state_memory=state_memory,
            max_leaves=max_leaves,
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
        super()._setup_learner_state()
        # ΔQ(s, a) of eq. 13: |δ| of the pair's latest update, real or simulated
        self.learner_state.add("delta_q", np.zeros((self.grid.n_cells, self.n_actions)))

    def _step_kernel(self) -> tuple[Callable[..., None], tuple[Any, ...]]:
        return erts_q_step, (
            *self._tree_kernel_args(),
            self._array("delta_q"),
            self.planning_steps,
            self.beta,
            self.gamma,
            self.exploration_rate,  # type: ignore[arg-type]
            self.exploration_weight,
            self.unvisited_count,
        )
