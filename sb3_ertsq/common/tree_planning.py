"""What ERTS-Q and tree-based Dyna-Q share: the tree model of section 3.2, I_R, and planning from the tree.

Both record each real i_t in I_R (Algorithm 2, step 4) and feed (i_t, a_t, i_{t+1}, r_{t+1}) to the tree model
(step 7); both plan T times per real step from a state drawn from I_R, predicting i_{t+1} = i_t + μ (eq. 17) and
updating Q on discrete(i_t), discrete(i_{t+1}) with eq. 3. They differ only in the planning action: eq. 13 for
ERTS-Q, uniformly random for tree-based Dyna-Q.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numba as nb
import numpy as np
import torch as th
from numba.experimental import structref
from stable_baselines3.common.type_aliases import GymEnv

from sb3_ertsq.common.component import ModelComponent
from sb3_ertsq.common.discretizer import cell_of
from sb3_ertsq.common.env_util import Bounds
from sb3_ertsq.common.kernel_arrays import KernelArraysType, component_fields, define_kernel_arrays
from sb3_ertsq.common.kernels import STAT_PLANNING_TD, STAT_PLANNING_UPDATES, q_update
from sb3_ertsq.common.policies import TabularPolicy
from sb3_ertsq.common.state_memory import N_SEEN, StateMemory, state_memory_draw, state_memory_record
from sb3_ertsq.common.tabular import TabularAlgorithm
from sb3_ertsq.common.tree_kernels import (
    descend,
    tree_add_sample,
    tree_count_planning,
    tree_predict_leaf,
    tree_split_key,
    tree_try_split,
)
from sb3_ertsq.common.tree_layout import SPLIT_RULES
from sb3_ertsq.common.tree_model import TreeModel
from sb3_ertsq.common.validation import MAX_PLANNING_STEPS, check_choice, check_int, check_real


@structref.register
class TreePlanningArraysType(KernelArraysType):
    pass


class TreePlanningArrays(structref.StructRefProxy):
    """Every array one learning step of ERTSQ / TreeDynaQ touches (n env copies, d dims, A actions, S cells).

    - the step buffers (``STEP_FIELDS``);
    - the tree model's seven arrays ``tree_node_int`` ... ``tree_params`` (:mod:`sb3_ertsq.common.tree_layout`);
    - I_R (:mod:`sb3_ertsq.common.state_memory`): ``recorded_states_rows``, ``_table``, ``_meta``;
    - ``delta_q`` (S, A): ΔQ of eq. 13, |δ| of each pair's latest update;
    - derived, never saved: ``leaf_cache`` (the leaf each recorded state was last found in,
      :func:`recorded_state_leaf`), the grid of discrete(·) ``grid_low``, ``grid_high``, ``grid_bins``, and scratch
      vectors ``mu``, ``next_point`` (d,).
    """


TRANSIENT_FIELDS = ("leaf_cache", "grid_low", "grid_high", "grid_bins", "mu", "next_point")
define_kernel_arrays(
    TreePlanningArrays,
    TreePlanningArraysType,
    (*component_fields("tree", TreeModel), *component_fields("recorded_states", StateMemory), "delta_q", *TRANSIENT_FIELDS),
)


@nb.njit(cache=True, error_model="numpy")
def learn_model(a: Any) -> None:
    """Algorithm 2, steps 4 and 7, for every env copy: i_t into I_R, (i_t, a_t, i_{t+1}, r_{t+1}) into the tree."""
    for k in range(a.state.shape[0]):
        n_seen = a.recorded_states_meta[N_SEEN]
        row = state_memory_record(a.recorded_states_rows, a.recorded_states_table, a.recorded_states_meta, a.state[k], a.rng)
        if row >= 0 and a.recorded_states_meta[N_SEEN] != n_seen:
            # a new state in this row: its leaf is found again from the root
            a.leaf_cache[row] = 0
        # Update-TreeModel (Algorithm 3): tree_insert's three steps, written here because they cost ~75-110 ns less a step
        # this way (tree_insert's docstring, benchmarks/bench_kernels.py)
        tree = (
            a.tree_node_int,
            a.tree_node_float,
            a.tree_leaf_stats,
            a.tree_sample_int,
            a.tree_sample_float,
            a.tree_meta,
            a.tree_params,
        )
        leaf = tree_add_sample(*tree, a.state[k], a.actions[k], a.next_state[k], a.rewards[k], a.terminated[k])
        if tree_split_key(a.tree_leaf_stats, a.tree_params, leaf, a.actions[k]) >= 0:
            tree_try_split(*tree, leaf, a.actions[k])


@nb.njit(cache=True, error_model="numpy")
def recorded_state_leaf(a: Any, row: int) -> int:
    """The leaf holding I_R's state ``row``, found from the leaf it was in last time.

    Splits only ever refine a leaf, so that leaf is an ancestor of the current one and the walk down from it gives
    exactly :func:`tree_lookup`'s answer — usually in zero steps instead of the tree's depth.
    """
    leaf = descend(a.tree_node_int, a.tree_node_float, a.leaf_cache[row], a.recorded_states_rows[row])
    a.leaf_cache[row] = leaf
    return leaf


@nb.njit(cache=True, error_model="numpy")
def draw_recorded_state(a: Any) -> tuple[int, int, int]:
    """Algorithm 4, step 2: a state i_t drawn uniformly from I_R, as (row, its leaf, s_t = discrete(i_t))."""
    row = state_memory_draw(a.recorded_states_meta, a.rng)
    leaf = recorded_state_leaf(a, row)
    return row, leaf, cell_of(a.recorded_states_rows[row], a.grid_low, a.grid_high, a.grid_bins)


@nb.njit(cache=True, error_model="numpy")
def simulated_update(a: Any, row: int, leaf: int, s: int, action: int, learning_rate: float, gamma: float) -> bool:
    """Algorithm 4, steps 4-6: predict (μ, r̄) for (i_t, ã), i_{t+1} = i_t + μ (eq. 17), eq. 3 on the cells.

    The planning step is counted for eq. 13 either way; when the leaf holds no sample of ã nothing is known to
    simulate, and no Q-update is made. Returns False when the update would make Q non-finite (it is then not applied).
    """
    tree_count_planning(a.tree_node_int, leaf, action)
    known, reward, terminal = tree_predict_leaf(a.tree_leaf_stats, a.tree_params, leaf, action, a.mu)
    if not known:
        return True
    point = a.recorded_states_rows[row]
    for d in range(point.shape[0]):
        # eq. 17, kept inside the state space
        a.next_point[d] = min(max(point[d] + a.mu[d], a.grid_low[d]), a.grid_high[d])
    s_next = cell_of(a.next_point, a.grid_low, a.grid_high, a.grid_bins)
    delta = q_update(a.q, s, action, reward, s_next, terminal, learning_rate, gamma)
    if not math.isfinite(delta):
        return False
    a.delta_q[s, action] = abs(delta)
    a.stats[STAT_PLANNING_TD] += abs(delta)
    a.stats[STAT_PLANNING_UPDATES] += 1.0
    return True


class TreeModelAlgorithm(TabularAlgorithm):
    """Base of ERTSQ and TreeDynaQ: Q-learning plus the tree model, I_R and T planning updates per real step.

    :param policy: the policy class or alias (only ``"TabularPolicy"``); an env id or env may come first instead
    :param env: the env id, gymnasium env or VecEnv to learn from
    :param learning_rate: β, in (0, 1]
    :param gamma: γ, in [0, 1]
    :param exploration_rate: ε, in [0, 1]
    :param planning_steps: T (the paper's planning number N), planning updates per real step, in [0, 100000]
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

    kernel_arrays = TreePlanningArrays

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
        self.planning_steps = check_int("planning_steps", planning_steps, 0, MAX_PLANNING_STEPS)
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

    def _component_specs(self) -> dict[str, tuple[type[ModelComponent], dict[str, Any]]]:
        return {
            "tree": (TreeModel, self._tree_config()),
            "recorded_states": (StateMemory, {"n_dims": self.grid.n_dims, "capacity": self.state_memory}),
        }

    def _component_labels(self) -> dict[str, str]:
        return {
            "tree": f"the tree model (max_leaves={self.max_leaves}, model_memory={self.model_memory})",
            "recorded_states": f"I_R (state_memory={self.state_memory})",
        }

    def _other_array_bytes(self) -> dict[str, int]:
        cells = self.grid.n_cells * self.n_actions
        return {
            "ΔQ of eq. 13 (one per Q-table entry)": 8 * cells,
            f"I_R's leaf cache (state_memory={self.state_memory})": 8 * self.state_memory,
        }

    def _setup_learner_state(self) -> None:
        # ΔQ(s, a): |δ| of the pair's latest update, real or simulated (eq. 13 reads it; kept by both methods)
        self.learner_state.add("delta_q", np.zeros((self.grid.n_cells, self.n_actions)))

    @property
    def tree_model(self) -> TreeModel:
        """The tree model, a view of this algorithm's live buffers (for introspection)."""
        return self._component("tree", TreeModel)

    @property
    def recorded_states(self) -> StateMemory:
        """I_R, a view of this algorithm's live buffers."""
        return self._component("recorded_states", StateMemory)

    def _transient_kernel_arrays(self) -> dict[str, np.ndarray]:
        grid = self.grid
        return {
            # derived state: the leaf cache starts at the root on every learn() call and is never saved
            "leaf_cache": np.zeros(self.state_memory, dtype=np.int64),
            "grid_low": grid.low,
            "grid_high": grid.high,
            "grid_bins": grid.bins,
            "mu": np.zeros(grid.n_dims),
            "next_point": np.zeros(grid.n_dims),
        }
