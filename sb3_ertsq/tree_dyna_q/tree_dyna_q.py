from __future__ import annotations

from collections.abc import Callable
from typing import Any

from sb3_ertsq.planning.tree_planning import PLAN_RANDOM, TreeModelAlgorithm, tree_planning_step


class TreeDynaQ(TreeModelAlgorithm):
    """Tree-based Dyna-Q (Hwang, Jiang & Chen, the paper's ref. [27]): the tree model of section 3.2 with planning
    from uniformly random actions.

    Identical to :class:`sb3_ertsq.ERTSQ` except for the planning action: each of the T planning updates takes a
    uniformly random action instead of the action-selection function of eq. 13. The defaults are the library's
    defaults, the same for every algorithm (docs/algorithms.md); the paper's settings per env (Tables I and III) are
    ``paper_hyperparams("treedynaq", env_id)`` of :mod:`sb3_ertsq.experiment`, from
    ``sb3_ertsq/hyperparams/treedynaq.yml``.
    The parameters are those of :class:`sb3_ertsq.planning.tree_planning.TreeModelAlgorithm`.
    """

    def _step_kernel(self) -> tuple[Callable[..., int], tuple[Any, ...]]:
        return tree_planning_step, (PLAN_RANDOM, self.planning_steps, self.beta, self.gamma, self.epsilon, 0.0, 0.0)
