from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numba as nb

from sb3_ertsq.common.faults import NON_FINITE_PLANNING_UPDATE, OK
from sb3_ertsq.common.kernels import advance, epsilon_greedy, real_updates_tracking, step_fault
from sb3_ertsq.common.rng import randint
from sb3_ertsq.common.tree_planning import TreeModelAlgorithm, draw_recorded_state, learn_model, simulated_update


@nb.njit(cache=True, error_model="numpy")
def tree_dyna_q_step(a: Any, planning_steps: int, learning_rate: float, gamma: float, exploration_rate: float) -> int:
    """One real step of tree-based Dyna-Q over the arrays ``a`` (a :class:`TreePlanningArrays`); a fault code or 0."""
    fault = step_fault(a, learning_rate, gamma)
    if fault:
        return fault
    # Algorithm 2, step 6: eq. 3 on the real transition, keeping |δ| as ΔQ
    real_updates_tracking(a, learning_rate, gamma)
    # steps 4 and 7: i_t into I_R, the transition into the tree model
    learn_model(a)
    # step 8: T planning updates per real step
    for _ in range(planning_steps * a.state.shape[0]):
        # Algorithm 4, step 2: i_t drawn from I_R
        row, leaf, s = draw_recorded_state(a)
        # step 3 of ref. [27]: a uniformly random action
        action = randint(a.rng, a.q.shape[1])
        # steps 4-6
        if not simulated_update(a, row, leaf, s, action, learning_rate, gamma):
            return NON_FINITE_PLANNING_UPDATE
    advance(a)
    epsilon_greedy(a.q, a.cell, exploration_rate, a.rng, a.actions)
    return OK


class TreeDynaQ(TreeModelAlgorithm):
    """Tree-based Dyna-Q (Hwang, Jiang & Chen, the paper's ref. [27]): the tree model of section 3.2 with planning
    from uniformly random actions.

    Identical to :class:`sb3_ertsq.ERTSQ` except for the planning action: each of the T planning updates takes a
    uniformly random action instead of the action-selection function of eq. 13. The defaults are the paper's
    mountain-car settings (Table I); per env, ``scripts/hyperparams/treedynaq.yml`` holds Tables I and III.
    The parameters are those of :class:`sb3_ertsq.common.tree_planning.TreeModelAlgorithm`.
    """

    def _step_kernel(self) -> tuple[Callable[..., int], tuple[Any, ...]]:
        return tree_dyna_q_step, (self.planning_steps, self.beta, self.gamma, self.exploration_rate)
