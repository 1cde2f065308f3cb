"""What ERTS-Q and tree-based Dyna-Q share: the tree model of section 3.2, I_R, and planning from the tree.

Both record each real i_t in I_R (Algorithm 2, step 4) and feed (i_t, a_t, i_{t+1}, r_{t+1}) to the tree model
(step 7); both plan T times per real step from a state drawn from I_R, predicting i_{t+1} = i_t + μ (eq. 17) and
updating Q on discrete(i_t), discrete(i_{t+1}) with eq. 3. They differ only in the planning action: eq. 13 for
ERTS-Q, uniformly random for tree-based Dyna-Q.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from typing import Any

import numba as nb
import numpy as np
import torch as th
from numba.core import types
from numba.experimental import structref
from stable_baselines3.common.type_aliases import GymEnv

from sb3_ertsq.common import state_memory, tree_model
from sb3_ertsq.common.discretizer import cell_of
from sb3_ertsq.common.env_util import Bounds
from sb3_ertsq.common.kernels import STAT_PLANNING_TD, STAT_PLANNING_UPDATES, q_update
from sb3_ertsq.common.policies import TabularPolicy
from sb3_ertsq.common.state_memory import N_SEEN, StateMemory, state_memory_draw, state_memory_record
from sb3_ertsq.common.tabular import TabularAlgorithm
from sb3_ertsq.common.transitions import TransitionSource
from sb3_ertsq.common.tree_model import (
    LEFT,
    RIGHT,
    SPLIT_DIM,
    SPLIT_RULES,
    SPLIT_VALUE,
    TreeModel,
    tree_add_sample,
    tree_count_planning,
    tree_predict_leaf,
    tree_split_key,
    tree_try_split,
)
from sb3_ertsq.common.validation import check_choice, check_int, check_real


@structref.register
class PlanningArraysType(types.StructRef):
    def preprocess_fields(self, fields: Any) -> tuple[Any, ...]:
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class PlanningArrays(structref.StructRefProxy):
    """Every array one learning step of ERTSQ / TreeDynaQ touches, handed to the compiled kernel as one argument.

    numba unboxes each array argument on every call (~70 ns apiece); these ~30 arrays as separate arguments would
    cost more than the whole planning. Fields (n env copies, d dims, A actions, S cells):

    - the step's buffers: ``q`` (S, A), ``rng``, ``stats``, ``state`` (n, d), ``cell``, ``actions``, ``next_state``,
      ``next_cell``, ``reset_state``, ``reset_cell``, ``rewards``, ``terminated`` (see ``TabularAlgorithm._step_kernel``);
    - the tree model's seven arrays (``sb3_ertsq.common.tree_model``): ``node_int`` ... ``params``;
    - I_R (``sb3_ertsq.common.state_memory``): ``ir_rows``, ``ir_table``, ``ir_meta``, and ``leaf_cache`` (the leaf each
      recorded state was last found in, :func:`recorded_state_leaf`);
    - the grid of discrete(·): ``low``, ``high``, ``bins``; scratch vectors ``mu``, ``next_point`` (d,);
    - ``delta_q`` (S, A): ΔQ of eq. 13, |δ| of each pair's latest update.
    """


PLANNING_FIELDS = (
    "q", "rng", "stats", "state", "cell", "actions", "next_state", "next_cell", "reset_state", "reset_cell", "rewards",
    "terminated", "node_int", "node_float", "leaf_stats", "sample_int", "sample_float", "meta", "params", "ir_rows",
    "ir_table", "ir_meta", "leaf_cache", "low", "high", "bins", "mu", "next_point", "delta_q",
)  # fmt: skip
structref.define_proxy(PlanningArrays, PlanningArraysType, PLANNING_FIELDS)


@nb.njit(cache=True, error_model="numpy")
def learn_model(a: Any) -> None:
    """Algorithm 2, steps 4 and 7, for every env copy: i_t into I_R, (i_t, a_t, i_{t+1}, r_{t+1}) into the tree."""
    for k in range(a.state.shape[0]):
        n_seen = a.ir_meta[N_SEEN]
        row = state_memory_record(a.ir_rows, a.ir_table, a.ir_meta, a.state[k], a.rng)
        if row >= 0 and a.ir_meta[N_SEEN] != n_seen:
            # a new state in this row: its leaf is found again from the root
            a.leaf_cache[row] = 0
        # Update-TreeModel (Algorithm 3), as tree_insert but spelled out: a call that holds the rare split inside
        # would cost numba's reference counting of the seven arrays on every step.
        tree = (a.node_int, a.node_float, a.leaf_stats, a.sample_int, a.sample_float, a.meta, a.params)
        leaf = tree_add_sample(*tree, a.state[k], a.actions[k], a.next_state[k], a.rewards[k], a.terminated[k])
        if tree_split_key(a.leaf_stats, a.params, leaf, a.actions[k]) >= 0:
            tree_try_split(*tree, leaf, a.actions[k])


@nb.njit(cache=True, error_model="numpy")
def recorded_state_leaf(
    node_int: np.ndarray, node_float: np.ndarray, leaf_cache: np.ndarray, row: int, point: np.ndarray
) -> int:
    """The leaf holding I_R's state ``row``, found from the leaf it was in last time.

    Splits only ever refine a leaf, so that leaf is an ancestor of the current one and the walk down from it gives
    exactly :func:`tree_lookup`'s answer — usually in zero steps instead of the tree's depth.
    """
    node = leaf_cache[row]
    while node_int[node, LEFT] >= 0:
        if point[node_int[node, SPLIT_DIM]] <= node_float[node, SPLIT_VALUE]:
            node = node_int[node, LEFT]
        else:
            node = node_int[node, RIGHT]
    leaf_cache[row] = node
    return node


@nb.njit(cache=True, error_model="numpy")
def draw_recorded_state(a: Any) -> tuple[int, int, int]:
    """Algorithm 4, step 2: a state i_t drawn uniformly from I_R, as (row, its leaf, s_t = discrete(i_t))."""
    row = state_memory_draw(a.ir_meta, a.rng)
    point = a.ir_rows[row]
    return row, recorded_state_leaf(a.node_int, a.node_float, a.leaf_cache, row, point), cell_of(point, a.low, a.high, a.bins)


@nb.njit(cache=True, error_model="numpy")
def simulated_update(a: Any, row: int, leaf: int, s: int, action: int, learning_rate: float, gamma: float) -> None:
    """Algorithm 4, steps 4-6: predict (μ, r̄) for (i_t, ã), i_{t+1} = i_t + μ (eq. 17), eq. 3 on the cells.

    The planning step is counted for eq. 13 either way; when the leaf holds no sample of ã nothing is known to
    simulate, and no Q-update is made.
    """
    tree_count_planning(a.node_int, leaf, action)
    known, reward, terminal = tree_predict_leaf(a.leaf_stats, a.params, leaf, action, a.mu)
    if not known:
        return
    point = a.ir_rows[row]
    for d in range(point.shape[0]):
        # eq. 17, kept inside the state space
        a.next_point[d] = min(max(point[d] + a.mu[d], a.low[d]), a.high[d])
    s_next = cell_of(a.next_point, a.low, a.high, a.bins)
    delta = q_update(a.q, s, action, reward, s_next, terminal, learning_rate, gamma)
    a.delta_q[s, action] = abs(delta)
    a.stats[STAT_PLANNING_TD] += abs(delta)
    a.stats[STAT_PLANNING_UPDATES] += 1.0


class TreeModelAlgorithm(TabularAlgorithm):
    """Base of ERTSQ and TreeDynaQ: Q-learning plus the tree model, I_R and T planning updates per real step.

    :param policy: the policy class or alias (only ``"TabularPolicy"``); an env id or env may come first instead
    :param env: the env id, gymnasium env or VecEnv to learn from
    :param learning_rate: β, in (0, 1]
    :param gamma: γ, in [0, 1]
    :param exploration_rate: ε, in [0, 1]
    :param planning_steps: T (the paper's planning number N), planning updates per real step (>= 0)
    :param sample_threshold: N_th of split condition 1 (N_a > N_th)
    :param state_variance_threshold: σ²_sth of condition 2, in grid cells squared (Δi is measured in cells of discrete(·))
    :param reward_variance_threshold: σ²_rth of condition 3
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
        self.planning_steps = check_int("planning_steps", planning_steps, 0)
        self.sample_threshold = check_int("sample_threshold", sample_threshold, 0)
        self.state_variance_threshold = check_real(
            "state_variance_threshold", state_variance_threshold, 0.0, np.inf, high_open=True
        )
        self.reward_variance_threshold = check_real(
            "reward_variance_threshold", reward_variance_threshold, 0.0, np.inf, high_open=True
        )
        self.split_rule = check_choice("split_rule", split_rule, tuple(SPLIT_RULES))
        self.model_memory = check_int("model_memory", model_memory, 1)
        self.state_memory = check_int("state_memory", state_memory, 1)
        self.max_leaves = check_int("max_leaves", max_leaves, 1)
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

    def _tree_config(self) -> dict[str, Any]:
        grid = self.grid
        # Δi is measured in cells of discrete(·), so σ²_sth compares with variances in cells² (docs/paper-notes.md).
        return {
            "n_dims": grid.n_dims,
            "n_actions": self.n_actions,
            "low": grid.low,
            "high": grid.high,
            "delta_scale": grid.cell_width,
            "sample_threshold": self.sample_threshold,
            "state_variance_threshold": self.state_variance_threshold,
            "reward_variance_threshold": self.reward_variance_threshold,
            "split_rule": self.split_rule,
            "memory": self.model_memory,
            "max_leaves": self.max_leaves,
        }

    def _setup_learner_state(self) -> None:
        for name, array in TreeModel(**self._tree_config()).arrays().items():
            self.learner_state.add(f"tree_{name}", array)
        for name, array in StateMemory(self.grid.n_dims, self.state_memory).arrays().items():
            self.learner_state.add(f"recorded_states_{name}", array)
        # ΔQ(s, a): |δ| of the pair's latest update, real or simulated (eq. 13 reads it; kept by both methods)
        self.learner_state.add("delta_q", np.zeros((self.grid.n_cells, self.n_actions)))

    @property
    def tree_model(self) -> TreeModel:
        """The tree model over this algorithm's live arrays (no copy), for introspection."""
        arrays = {name: self._array(f"tree_{name}") for name in tree_model.ARRAY_NAMES}
        return TreeModel.from_arrays(arrays, copy=False, **self._tree_config())

    @property
    def recorded_states(self) -> StateMemory:
        """I_R over this algorithm's live arrays (no copy)."""
        arrays = {name: self._array(f"recorded_states_{name}") for name in state_memory.ARRAY_NAMES}
        return StateMemory.from_arrays(arrays, copy=False, n_dims=self.grid.n_dims, capacity=self.state_memory)

    def _learner_state_problems(self) -> list[str]:
        problems = []
        for what in ("tree_model", "recorded_states"):
            try:
                getattr(self, what)
            except (ValueError, TypeError) as error:
                problems.append(f"the {what.replace('_', ' ')} is inconsistent: {error}")
        return problems

    def _bind_kernel(
        self, source: TransitionSource, state: np.ndarray, cell: np.ndarray, actions: np.ndarray
    ) -> Callable[[], None]:
        kernel, scalars = self._step_kernel()
        grid = self.grid
        tree = tuple(self._array(f"tree_{name}") for name in tree_model.ARRAY_NAMES)
        recorded = tuple(self._array(f"recorded_states_{name}") for name in state_memory.ARRAY_NAMES)
        # The leaf cache is derived state: it starts at the root on every learn() call and is never saved.
        leaf_cache = np.zeros(self.state_memory, dtype=np.int64)
        arrays = PlanningArrays(
            self.policy.q_table,
            self._array("rng_state"),
            self._array("stats"),
            state,
            cell,
            actions,
            source.next_state,
            source.next_cell,
            source.reset_state,
            source.reset_cell,
            source.rewards,
            source.terminated,
            *tree,
            *recorded,
            leaf_cache,
            grid.low,
            grid.high,
            grid.bins,
            np.zeros(grid.n_dims),
            np.zeros(grid.n_dims),
            self._array("delta_q"),
        )
        return functools.partial(kernel, arrays, *scalars)
