from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

import numba as nb
import numpy as np

from sb3_ertsq.common.discretizer import cell_of
from sb3_ertsq.common.kernels import advance, epsilon_greedy, real_updates
from sb3_ertsq.common.rng import randint
from sb3_ertsq.common.state_memory import state_memory_draw
from sb3_ertsq.common.tree_model import tree_count_planning, tree_lookup
from sb3_ertsq.common.tree_planning import TreeModelAlgorithm, learn_model, simulated_update

SelfTreeDynaQ = TypeVar("SelfTreeDynaQ", bound="TreeDynaQ")


@nb.njit(cache=True, error_model="numpy")
def tree_dyna_q_step(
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
    planning_steps: int,
    learning_rate: float,
    gamma: float,
    exploration_rate: float,
) -> None:
    # Algorithm 2, step 6: eq. 3 on the real transition
    real_updates(q, cell, actions, rewards, next_cell, terminated, learning_rate, gamma, stats)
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
    # step 8: T planning updates per real step
    n_actions = q.shape[1]
    for _ in range(planning_steps * state.shape[0]):
        # Algorithm 4, step 2: i_t drawn from I_R
        point = ir_rows[state_memory_draw(ir_meta, rng)]
        leaf = tree_lookup(node_int, node_float, point)
        s = cell_of(point, low, high, bins)
        # step 3 of ref. [27]: a uniformly random action
        action = randint(rng, n_actions)
        tree_count_planning(node_int, leaf, action)
        # steps 4-6
        simulated_update(
            q, leaf_stats, params, leaf, point, s, action, low, high, bins, mu, next_point, learning_rate, gamma, stats
        )
    advance(state, cell, reset_state, reset_cell)
    epsilon_greedy(q, cell, exploration_rate, rng, actions)


class TreeDynaQ(TreeModelAlgorithm):
    """Tree-based Dyna-Q (Hwang, Jiang & Chen, the paper's ref. [27]): the tree model of section 3.2 with planning
    from uniformly random actions.

    Identical to :class:`sb3_ertsq.ERTSQ` except for the planning action: each of the T planning updates takes a
    uniformly random action instead of the action-selection function of eq. 13. The defaults are the paper's
    mountain-car settings (Table I); per env, ``scripts/hyperparams/treedynaq.yml`` holds Tables I and III.
    The parameters are those of :class:`sb3_ertsq.common.tree_planning.TreeModelAlgorithm`.
    """

    def _step_kernel(self) -> tuple[Callable[..., None], tuple[Any, ...]]:
        return tree_dyna_q_step, (
            *self._tree_kernel_args(),
            self.planning_steps,
            self.beta,  # type: ignore[arg-type]
            self.gamma,
            self.exploration_rate,
        )
