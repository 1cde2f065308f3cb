"""What ERTS-Q and tree-based Dyna-Q share: the tree model of section 3.2, I_R, and planning from the tree.

Both record each real i_t in I_R (Algorithm 2, step 4) and feed (i_t, a_t, i_{t+1}, r_{t+1}) to the tree model
(step 7); both plan T times per real step from a state drawn from I_R, predicting i_{t+1} = i_t + μ (eq. 17) and
updating Q on discrete(i_t), discrete(i_{t+1}) with eq. 3. They differ only in the planning action: eq. 13 for
ERTS-Q, uniformly random for tree-based Dyna-Q.
"""

from __future__ import annotations

import contextlib
import math
import warnings
from collections.abc import Callable, Iterator, Sequence
from multiprocessing.context import BaseContext
from typing import TYPE_CHECKING, Any, ClassVar

import numba as nb
import numpy as np
import torch as th
from numba.experimental import structref
from stable_baselines3.common.type_aliases import GymEnv

from sb3_ertsq.common.base_class import ComponentT, TabularAlgorithm
from sb3_ertsq.common.kernels import (
    STAT_PLANNING_TD,
    STAT_PLANNING_UPDATES,
    advance,
    epsilon_greedy,
    q_target,
    q_update,
    real_updates_tracking,
    step_fault,
)
from sb3_ertsq.common.policies import TabularPolicy
from sb3_ertsq.common.schedules import Schedule
from sb3_ertsq.core.faults import DESCRIPTIONS, NON_FINITE_PLANNING_UPDATE, OK, NonFiniteValueError
from sb3_ertsq.core.rng import randint
from sb3_ertsq.core.structs import KernelArraysType, bind_kernel, define_kernel_arrays, make_kernel_arrays, rebind_kernel
from sb3_ertsq.core.validation import MAX_PLANNING_STEPS, check_choice, check_int, check_real
from sb3_ertsq.models.component import ModelComponent, component_fields
from sb3_ertsq.models.state_memory import N_SEEN, StateMemory, state_memory_draw, state_memory_record
from sb3_ertsq.models.tree.kernels import (
    descend,
    tree_add_sample,
    tree_count_planning,
    tree_predict_leaf,
    tree_split_key,
    tree_try_split,
)
from sb3_ertsq.models.tree.layout import N_PARAMS_FIXED, PLAN_COUNT, PLAN_COUNT_A, SPLIT_RULES
from sb3_ertsq.models.tree.model import TreeModel
from sb3_ertsq.planning.action_selection import select_action
from sb3_ertsq.planning.process.planner import start_methods
from sb3_ertsq.representation.uniform_grid import Bounds, cell_of
from sb3_ertsq.vec_env.transitions import TransitionSource
from sb3_ertsq.vec_env.util import describe_env

if TYPE_CHECKING:
    from sb3_ertsq.planning.process.planner import PlannerProcess
    from sb3_ertsq.planning.process.shared_arrays import SharedBlock

# planner=: where the tree model, I_R and planning run (docs/planner.md)
PLANNER_MODES = ("inline", "lockstep", "async")
DEFAULT_PLANNER = "inline"
MAX_PLANNER_WINDOW = 10_000_000
# learn() warns when the tree is still one leaf after this many samples (or 100 x (N_th + 1) x actions, if more)
UNSPLIT_WARNING_SAMPLES = 20_000
# state_variance_units=: Δi in fractions of each dimension's range, or in cells of discrete(·) (the paper's settings)
STATE_VARIANCE_UNITS = ("range", "cells")
# Table I's σ²_sth, 0.032411465 cells² of the 40 x 40 grid, in squared fractions of the range: 0.032411465 / 40²
TABLE_I_STATE_VARIANCE_IN_RANGES = 0.032411465 / 40**2


@structref.register
class TreePlanningArraysType(KernelArraysType):
    pass


class TreePlanningArrays(structref.StructRefProxy):
    """Every array one learning step of ERTSQ / TreeDynaQ touches (n env copies, d dims, A actions, S cells).

    - the step buffers (``STEP_FIELDS``);
    - the tree model's seven arrays ``tree_node_int`` ... ``tree_params`` (:mod:`sb3_ertsq.models.tree.layout`);
    - I_R (:mod:`sb3_ertsq.models.state_memory`): ``recorded_states_rows``, ``_table``, ``_meta``;
    - ``delta_q`` (S, A): ΔQ of eq. 13, |δ| of each pair's latest update (or, with ``delta_q="accumulated"``, the
      |δ| of its real updates since it was last planned);
    - ``cell_plan_counts`` (S, 1 + A), or (1, 1 + A) when unused: C of eq. 13 per cell of discrete(·) instead of per
      leaf (``planning_counts="cell"``), the total in column 0 and action a's in column 1 + a;
    - derived, never saved: ``leaf_cache`` (the leaf each recorded state was last found in,
      :func:`recorded_state_leaf`), the grid of discrete(·) ``grid_low``, ``grid_high``, ``grid_bins``, and scratch
      vectors ``mu``, ``next_point`` (d,) and ``predicted_delta_q`` (A,).
    """


TRANSIENT_FIELDS = ("leaf_cache", "grid_low", "grid_high", "grid_bins", "mu", "next_point", "predicted_delta_q")
define_kernel_arrays(
    TreePlanningArrays,
    TreePlanningArraysType,
    (
        *component_fields("tree", TreeModel),
        *component_fields("recorded_states", StateMemory),
        "delta_q",
        "cell_plan_counts",
        *TRANSIENT_FIELDS,
    ),
)


@nb.njit(cache=True, error_model="numpy", inline="always")
def learn_transition(a: Any, state: np.ndarray, action: int, next_state: np.ndarray, reward: float, terminated: bool) -> int:
    """Algorithm 2, steps 4 and 7, for one transition: i_t into I_R, (i_t, a_t, i_{t+1}, r_{t+1}) into the tree.
    Returns i_t's row in I_R (-1 when I_R, full, did not keep it)."""
    n_seen = a.recorded_states_meta[N_SEEN]
    row = state_memory_record(a.recorded_states_rows, a.recorded_states_table, a.recorded_states_meta, state, a.rng)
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
    leaf = tree_add_sample(*tree, state, action, next_state, reward, terminated)
    if tree_split_key(a.tree_leaf_stats, a.tree_params, leaf, action) >= 0:
        tree_try_split(*tree, leaf, action)
    return row


@nb.njit(cache=True, error_model="numpy")
def learn_model(a: Any) -> None:
    """Algorithm 2, steps 4 and 7, for every env copy's transition of this step."""
    for k in range(a.state.shape[0]):
        learn_transition(a, a.state[k], a.actions[k], a.next_state[k], a.rewards[k], a.terminated[k])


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
def simulated_next_cell(a: Any, row: int, leaf: int, action: int) -> tuple[bool, float, bool, int]:
    """(known, r̄, terminal, s_{t+1}) that the tree model predicts for I_R's state ``row`` in ``leaf`` and
    ``action``: i_{t+1} = i_t + μ (eq. 17), kept inside the state space; s_{t+1} is -1 when nothing is known."""
    known, reward, terminal = tree_predict_leaf(a.tree_leaf_stats, a.tree_params, leaf, action, a.mu)
    if not known:
        return False, 0.0, False, -1
    point = a.recorded_states_rows[row]
    for d in range(point.shape[0]):
        a.next_point[d] = min(max(point[d] + a.mu[d], a.grid_low[d]), a.grid_high[d])
    return True, reward, terminal, cell_of(a.next_point, a.grid_low, a.grid_high, a.grid_bins)


@nb.njit(cache=True, error_model="numpy")
def simulated_update(
    a: Any, row: int, leaf: int, s: int, action: int, learning_rate: float, gamma: float, rule: int = 0
) -> bool:
    """Algorithm 4, steps 4-6: predict (μ, r̄) for (i_t, ã), i_{t+1} = i_t + μ (eq. 17), eq. 3 on the cells.

    The planning step is counted for eq. 13 either way (per leaf, and per cell with ``PLAN_CELL_COUNTS``); when the
    leaf holds no sample of ã nothing is known to simulate, and no Q-update is made. Returns False when the update
    would make Q non-finite (it is then not applied).
    """
    tree_count_planning(a.tree_node_int, leaf, action)
    if rule & PLAN_CELL_COUNTS:
        a.cell_plan_counts[s, 0] += 1
        a.cell_plan_counts[s, 1 + action] += 1
    known, reward, terminal, s_next = simulated_next_cell(a, row, leaf, action)
    if not known:
        return True
    delta = q_update(a.q, s, action, reward, s_next, terminal, learning_rate, gamma)
    if not math.isfinite(delta):
        return False
    # ΔQ: this update's |δ|; accumulated: the pair was planned, its account starts again from 0
    a.delta_q[s, action] = 0.0 if rule & PLAN_ACCUMULATED else abs(delta)
    a.stats[STAT_PLANNING_TD] += abs(delta)
    a.stats[STAT_PLANNING_UPDATES] += 1.0
    return True


# The planning action of step 3 of Algorithm 4: ERTS-Q's eq. 13, or tree-based Dyna-Q's uniformly random action.
# ``rule`` is a set of bits: PLAN_RANDOM, or eq. 13 (0) read as ERTSQ's options say (docs/paper-notes.md):
# PLAN_EQ13_RELATIVE, ΔQ relative to the state's largest (delta_q_scale="relative"); PLAN_ACCUMULATED, ΔQ the |δ|
# of real updates since the pair was last planned (delta_q="accumulated"); PLAN_PREDICTED, ΔQ the |δ| the tree's
# prediction for (i_t, a) would give now (delta_q="predicted"); PLAN_CELL_COUNTS, C per cell of discrete(·)
# (planning_counts="cell"); PLAN_LOG1P, log(1 + C) in the bonus (exploration_log="log1p").
PLAN_EQ13 = 0
PLAN_RANDOM = 1
PLAN_EQ13_RELATIVE = 2
PLAN_ACCUMULATED = 4
PLAN_PREDICTED = 8
PLAN_CELL_COUNTS = 16
PLAN_LOG1P = 32


@nb.njit(cache=True, error_model="numpy")
def predicted_delta_q(a: Any, row: int, leaf: int, s: int, gamma: float) -> np.ndarray:
    """|δ| of eq. 3 for each action as the tree model would simulate it from I_R's state ``row`` now (0 where the
    leaf holds no sample of the action), in the scratch vector ``a.predicted_delta_q``."""
    out = a.predicted_delta_q
    for action in range(out.shape[0]):
        known, reward, terminal, s_next = simulated_next_cell(a, row, leaf, action)
        out[action] = abs(q_target(a.q, reward, s_next, terminal, gamma) - a.q[s, action]) if known else 0.0
    return out


@nb.njit(cache=True, error_model="numpy", inline="always")
def planning_update(
    a: Any, rule: int, learning_rate: float, gamma: float, exploration_weight: float, unvisited_count: float
) -> bool:
    """One planning update of Algorithm 4 (steps 2-6); False when it would make Q non-finite (not applied)."""
    # step 2: i_t drawn from I_R
    row, leaf, s = draw_recorded_state(a)
    # step 3: the action selection function, eq. 13 (ERTS-Q), or a uniformly random action (ref. [27])
    if rule & PLAN_RANDOM:
        action = randint(a.rng, a.q.shape[1])
    else:
        delta_q = predicted_delta_q(a, row, leaf, s, gamma) if rule & PLAN_PREDICTED else a.delta_q[s]
        if rule & PLAN_CELL_COUNTS:
            action = select_action(
                delta_q,
                a.cell_plan_counts,
                s,
                1,
                a.cell_plan_counts[s, 0],
                exploration_weight,
                unvisited_count,
                a.rng,
                (rule & PLAN_EQ13_RELATIVE) != 0,
                (rule & PLAN_LOG1P) != 0,
            )
        else:
            action = select_action(
                delta_q,
                a.tree_node_int,
                leaf,
                PLAN_COUNT_A,
                a.tree_node_int[leaf, PLAN_COUNT],
                exploration_weight,
                unvisited_count,
                a.rng,
                (rule & PLAN_EQ13_RELATIVE) != 0,
                (rule & PLAN_LOG1P) != 0,
            )
    # steps 4-6
    return simulated_update(a, row, leaf, s, action, learning_rate, gamma, rule)


@nb.njit(cache=True, error_model="numpy")
def tree_planning_step(
    a: Any,
    rule: int,
    planning_steps: int,
    learning_rate: float,
    gamma: float,
    exploration_rate: float,
    exploration_weight: float,
    unvisited_count: float,
) -> int:
    """One real step of ERTS-Q or tree-based Dyna-Q (``rule``) over a :class:`TreePlanningArrays`; a fault code or 0."""
    fault = step_fault(a, learning_rate, gamma)
    if fault:
        return fault
    # Algorithm 2, step 6: eq. 3 on the real transition, keeping |δ| as ΔQ for eq. 13
    real_updates_tracking(a, learning_rate, gamma, (rule & PLAN_ACCUMULATED) != 0)
    # steps 4 and 7: i_t into I_R, the transition into the tree model
    learn_model(a)
    # step 8: Algorithm 4, T planning updates per real step
    for _ in range(planning_steps * a.state.shape[0]):
        if not planning_update(a, rule, learning_rate, gamma, exploration_weight, unvisited_count):
            return NON_FINITE_PLANNING_UPDATE
    advance(a)
    epsilon_greedy(a.q, a.cell, exploration_rate, a.rng, a.actions)
    return OK


class TreeModelAlgorithm(TabularAlgorithm):
    """Base of ERTSQ and TreeDynaQ: Q-learning plus the tree model, I_R and T planning updates per real step.

    :param policy: the policy class or alias (only ``"TabularPolicy"``); an env id or env may come first instead
    :param env: the env id, gymnasium env or VecEnv to learn from
    :param learning_rate: β, in (0, 1], or an SB3 schedule (a callable of the progress remaining)
    :param gamma: γ, in [0, 1]
    :param exploration_rate: ε, in [0, 1], or an SB3 schedule
    :param exploration_fraction: with a value, ε follows DQN's linear schedule from ``exploration_initial_eps`` to
        ``exploration_final_eps`` over this fraction of learning (None: ``exploration_rate`` throughout)
    :param exploration_initial_eps: ε at the start of DQN's schedule
    :param exploration_final_eps: ε at the end of DQN's schedule (None: ``exploration_rate``)
    :param planning_steps: T (the paper's planning number N), planning updates per real step, in [0, 100000]
    :param sample_threshold: N_th of split condition 1 (N_a > N_th)
    :param state_variance_threshold: σ²_sth of condition 2, in the units of ``state_variance_units`` squared
        (``learn()`` warns once when the tree is still one leaf after 20,000 samples: the thresholds do not fit the env)
    :param reward_variance_threshold: σ²_rth of condition 3
    :param terminal_variance_threshold: σ²_tth of our condition 4: a leaf also splits where the variance p(1 - p) of
        its terminal flag exceeds it, in [0, 0.25) (docs/tree-model.md); None (the paper's tree) turns it off
    :param state_variance_units: what Δi is measured in for condition 2: ``"range"``, fractions of each dimension's
        range (the same tree whatever the grid of discrete(·)), or ``"cells"``, cells of discrete(·) (the paper's
        settings are in cells; docs/paper-notes.md)
    :param split_rule: ``"aom"`` (eq. 7), ``"mor"`` (eq. 19) or ``"uss"`` (eq. 20)
    :param model_memory: the most samples the tree keeps (a FIFO ring; leaf statistics cover the stored ones)
    :param state_memory: the most distinct states I_R keeps (a reservoir sample once full)
    :param max_leaves: the tree stops splitting at this many leaves
    :param planner: where the tree model, I_R and planning run: ``"inline"`` (in the learner's process),
        ``"lockstep"`` (their own process, the learner waiting for each step's planning: results bit-identical to
        inline) or ``"async"`` (their own process, planning while the learner acts; docs/planner.md)
    :param planner_window: async: how many real steps planning may fall behind acting (>= n_envs)
    :param planner_timeout: seconds the learner waits for the planner process before raising PlannerTimeoutError
    :param planner_start_method: the multiprocessing start method or context of the planner process (None:
        forkserver where available, else spawn)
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

    kernel_arrays: ClassVar[type] = TreePlanningArrays
    # where this class can plan (PrioritizedERTSQ: inline only)
    planner_modes: tuple[str, ...] = PLANNER_MODES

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
        sample_threshold: int = 10,
        state_variance_threshold: float = TABLE_I_STATE_VARIANCE_IN_RANGES,
        reward_variance_threshold: float = 0.01,
        terminal_variance_threshold: float | None = 0.01,
        state_variance_units: str = "range",
        split_rule: str = "aom",
        model_memory: int = 50_000,
        state_memory: int = 100_000,
        max_leaves: int = 4096,
        planner: str = DEFAULT_PLANNER,
        planner_window: int = 256,
        planner_timeout: float = 30.0,
        planner_start_method: str | BaseContext | None = None,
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
        self.terminal_variance_threshold = (
            None
            if terminal_variance_threshold is None
            else check_real("terminal_variance_threshold", terminal_variance_threshold, 0.0, 0.25, high_open=True)
        )
        self.state_variance_units = check_choice("state_variance_units", state_variance_units, STATE_VARIANCE_UNITS)
        self.split_rule = check_choice("split_rule", split_rule, tuple(SPLIT_RULES))
        self.model_memory = check_int("model_memory", model_memory, 1)
        self.state_memory = check_int("state_memory", state_memory, 1)
        self.max_leaves = check_int("max_leaves", max_leaves, 1)
        self.planner = check_choice("planner", planner, PLANNER_MODES)
        self.planner_window = check_int("planner_window", planner_window, 1, MAX_PLANNER_WINDOW)
        self.planner_timeout = check_real("planner_timeout", planner_timeout, 0.0, np.inf, low_open=True, high_open=True)
        if isinstance(planner_start_method, BaseContext):
            self._planner_context: BaseContext | None = planner_start_method
            self.planner_start_method: str | None = planner_start_method.get_start_method()
        else:
            self._planner_context = None
            methods = start_methods()
            self.planner_start_method = (
                None if planner_start_method is None else check_choice("planner_start_method", planner_start_method, methods)
            )
        self._planner: PlannerProcess | None = None
        self._model_block: SharedBlock | None = None
        self._warned_unsplit = False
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
        # Δi is measured in fractions of each dimension's range, or in cells of discrete(·) (the paper's settings),
        # and σ²_sth compares with its variance in those units squared (docs/paper-notes.md)
        delta_scale = grid.high - grid.low if self.state_variance_units == "range" else grid.cell_width
        return {
            "n_dims": grid.n_dims,
            "n_actions": self.n_actions,
            "low": grid.low,
            "high": grid.high,
            "delta_scale": delta_scale,
            "sample_threshold": self.sample_threshold,
            "state_variance_threshold": self.state_variance_threshold,
            "reward_variance_threshold": self.reward_variance_threshold,
            "split_rule": self.split_rule,
            "memory": self.model_memory,
            "max_leaves": self.max_leaves,
            "terminal_variance_threshold": (
                math.inf if self.terminal_variance_threshold is None else self.terminal_variance_threshold
            ),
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
        sizes = {
            "ΔQ of eq. 13 (one per Q-table entry)": 8 * cells,
            f"I_R's leaf cache (state_memory={self.state_memory})": 8 * self.state_memory,
        }
        if self._counts_per_cell:
            sizes["planning counts per cell (planning_counts='cell')"] = 8 * (cells + self.grid.n_cells)
        return sizes

    def _setup_learner_state(self) -> None:
        # ΔQ(s, a): |δ| of the pair's latest update, real or simulated (eq. 13 reads it; kept by both methods)
        self.learner_state.add("delta_q", np.zeros((self.grid.n_cells, self.n_actions)))
        # C of eq. 13 per cell (planning_counts="cell"): total, then one per action; one unused row otherwise
        rows = self.grid.n_cells if self._counts_per_cell else 1
        self.learner_state.add("cell_plan_counts", np.zeros((rows, 1 + self.n_actions), dtype=np.int64))

    @property
    def tree_model(self) -> TreeModel:
        """The tree model, a view of this algorithm's live buffers (for introspection); during ``learn()`` with
        ``planner="async"``, a copy taken while the planner is paused."""
        return self._snapshot("tree", TreeModel)

    @property
    def recorded_states(self) -> StateMemory:
        """I_R, a view of this algorithm's live buffers (a paused copy while an async planner runs)."""
        return self._snapshot("recorded_states", StateMemory)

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
            "predicted_delta_q": np.zeros(self.n_actions),
        }

    # ------------------------------------------------------------------ the planner process (planner != "inline")
    def _place_arrays(self) -> None:
        self._stop_planner()
        self._model_block = None
        if self.planner == "inline":
            return
        from sb3_ertsq.planning.process.shared_arrays import SharedBlock

        # the Q-table and every learned array in one shared block that the planner process maps too
        arrays = {"q_table": self.policy.q_table, **self.learner_state.views()}
        block = SharedBlock.holding(arrays)
        self.policy.arrays.register_buffer("q_table", th.from_numpy(block.arrays["q_table"]))
        self.policy.q_table = block.arrays["q_table"]
        for name in self.learner_state.views():
            self.learner_state.register_buffer(name, th.from_numpy(block.arrays[name]))
        self._model_block = block

    def _ensure_planner(self, n_envs: int) -> PlannerProcess:
        """The running planner process for ``n_envs`` env copies, started if needed (lazily, on ``learn()``)."""
        from sb3_ertsq.core.rng import seed_state
        from sb3_ertsq.planning.process.planner import PlannerProcess, resolve_context

        if self._planner is not None and (not self._planner.alive or self._planner.n_envs != n_envs):
            self._stop_planner()
        if self._planner is None:
            if self.planner == "async" and self.planner_window < n_envs:
                raise ValueError(
                    f"planner_window={self.planner_window} is narrower than one step of the {n_envs} env copies: the "
                    f"learner could never hand a step over; use planner_window >= {n_envs}"
                )
            assert self._model_block is not None
            from sb3_ertsq.models.repair import prepare_repairs

            prepare_repairs(self._component("tree", TreeModel), self._component("recorded_states", StateMemory))
            grid = self.grid
            self._planner = PlannerProcess(
                self.planner,
                self._model_block,
                (grid.low, grid.high, grid.bins),
                self.state_memory,
                n_envs,
                grid.n_dims,
                n_envs if self.planner == "lockstep" else self.planner_window,
                self.planner_timeout,
                resolve_context(self._planner_context or self.planner_start_method),
                # async plans from its own PRNG stream (lockstep shares the learner's)
                seed_state(None if self.seed is None else self.seed + 0x5EED),
            )
        return self._planner

    def _bind_kernel(
        self, source: TransitionSource, state: np.ndarray, cell: np.ndarray, actions: np.ndarray
    ) -> Callable[[], int]:
        if self.planner == "inline":
            return super()._bind_kernel(source, state, cell, actions)
        from sb3_ertsq.planning.process import kernels as pk

        _, (rule, steps, beta, gamma, epsilon, weight, unvisited) = self._step_kernel()
        planner = self._ensure_planner(source.n_envs)
        try:
            planner.begin_learn((rule, steps, gamma, weight, unvisited), beta, self.planner_timeout)
        except BaseException as error:
            self._learning_failed(error)
            raise
        arrays = {**self._step_arrays(source, state, cell, actions), **planner.channel.arrays}
        struct = make_kernel_arrays(pk.ProcessLearnerArrays, arrays)
        self._act = bind_kernel(pk.learner_act, struct, epsilon)
        accumulate = (rule & PLAN_ACCUMULATED) != 0
        self._send = bind_kernel(
            pk.learner_step, struct, steps, beta, gamma, epsilon, planner.window, self.planner == "async", accumulate
        )
        return self._send

    def _rebind_kernel(self, learn_step: Callable[[], int]) -> Callable[[], int]:
        if self.planner == "inline":
            return super()._rebind_kernel(learn_step)
        _, (rule, steps, beta, gamma, epsilon, _, _) = self._step_kernel()
        assert self._planner is not None
        self._planner.set_learning_rate(beta)
        self._act = rebind_kernel(self._act, epsilon)
        accumulate = (rule & PLAN_ACCUMULATED) != 0
        self._send = rebind_kernel(
            self._send, steps, beta, gamma, epsilon, self._planner.window, self.planner == "async", accumulate
        )
        return self._send

    def _step_status(self, status: int, source: TransitionSource, cell: np.ndarray, actions: np.ndarray) -> None:
        from sb3_ertsq.planning.process import kernels as pk

        planner = self._planner
        if planner is not None and status in (pk.BLOCKED, pk.HANDED_OVER):
            # async: the rate limiter held the step back (nothing was done): wait for the planner, then try again
            while status == pk.BLOCKED and not planner.fault:
                planner.wait_for_progress()
                status = self._send()
            # lockstep: the step is with the planner; once its model update and T planning updates are made, act
            if status == pk.HANDED_OVER and not planner.fault:
                planner.wait_for_step()
                if not planner.fault:
                    self._act()
                    status = OK
            status = planner.fault or status
            if status == OK:
                return
        super()._step_status(status, source, cell, actions)

    def _upgrade_arrays(self, arrays: dict[str, dict[str, np.ndarray]]) -> dict[str, dict[str, np.ndarray]]:
        learner_state = dict(arrays.get("learner_state", {}))
        # files written before condition 4 hold tree params without σ²_tth: theirs is off (inf)
        params = learner_state.get("tree_params")
        if params is not None and params.shape == (N_PARAMS_FIXED - 1 + self.grid.n_dims,):
            learner_state["tree_params"] = np.append(params, math.inf)
        # files written before planning_counts: their counts were per leaf, and no cell count was kept
        if "cell_plan_counts" not in learner_state and "delta_q" in learner_state:
            learner_state["cell_plan_counts"] = np.zeros_like(self.learner_state.view("cell_plan_counts"))
        return {**arrays, "learner_state": learner_state}

    def _learner_state_problems(self, learner_state: dict[str, np.ndarray]) -> list[str]:
        problems = super()._learner_state_problems(learner_state)
        counts = learner_state.get("cell_plan_counts")
        if counts is not None and counts.ndim == 2 and counts.dtype.kind == "i":
            if np.any(counts < 0) or np.any(counts[:, 0] != counts[:, 1:].sum(axis=1)):
                problems.append("cell_plan_counts: a cell's total is not the sum of its per-action counts")
        return problems

    @property
    def _counts_per_cell(self) -> bool:
        """Whether C of eq. 13 is kept per cell of discrete(·) (ERTSQ's ``planning_counts="cell"``) besides per leaf."""
        return False

    def _learning_ended(self) -> None:
        self._finish_planner()
        self._warn_if_unsplit()

    def _warn_if_unsplit(self) -> None:
        """Say once when the tree has stayed one leaf after many samples: its split thresholds do not fit the env."""
        tree = self._component("tree", TreeModel)
        enough = max(UNSPLIT_WARNING_SAMPLES, 100 * (self.sample_threshold + 1) * self.n_actions)
        if self._warned_unsplit or tree.n_leaves > 1 or tree.n_inserts < enough:
            return
        self._warned_unsplit = True
        samples = tree.samples()
        scaled = samples["delta"] / tree.delta_scale  # Δi in the units of σ²_sth
        units = "squared grid cells" if self.state_variance_units == "cells" else "squared fractions of the range"
        grid_hint = f" (bins={self._grid_bins})" if self.state_variance_units == "cells" else ""
        warnings.warn(
            f"{type(self).__name__}: the tree model has not split after {tree.n_inserts} samples (1 leaf), so planning "
            f"draws every prediction from one mean. Split condition 2 needs a variance of Δi above "
            f"state_variance_threshold={self.state_variance_threshold:g} {units}{grid_hint}; the stored Δi vary by "
            f"{[float(f'{v:.4g}') for v in scaled.var(axis=0)]}; or condition 3 a reward variance above "
            f"reward_variance_threshold={self.reward_variance_threshold:g} (stored: {float(samples['reward'].var()):.6g}); "
            "lower them",
            UserWarning,
            stacklevel=3,
        )

    def _finish_planner(self) -> None:
        planner = self._planner
        if planner is None:
            return
        try:
            planner.end_learn()
        except BaseException as error:
            self._learning_failed(error)
            raise
        self._fold_planner_stats()
        if planner.fault:
            self._learning_failed(None)
            raise NonFiniteValueError(f"{describe_env(self.env)}: the planner refused {DESCRIPTIONS[planner.fault]}")

    def _learning_failed(self, error: BaseException | None) -> None:
        # Ctrl-C, a fault or a planner error: leave no process behind; the arrays stay in the learner's block
        if self._planner is None:
            return
        from sb3_ertsq.planning.process.planner import PlannerTimeoutError

        self._fold_planner_stats()
        self._stop_planner(graceful=not isinstance(error, PlannerTimeoutError))
        # a planner that died mid-update may have left the tree or I_R half-changed: check, and mend (model_repair)
        from sb3_ertsq.models.repair import repair_state_memory, repair_tree

        for done in (repair_tree(self._component("tree", TreeModel)), repair_state_memory(self.recorded_states)):
            if done is not None and error is not None:
                error.add_note(done)

    def _fold_planner_stats(self) -> None:
        """async: add the planner's own planning statistics to the model's (lockstep writes them in place)."""
        if self._planner is not None and self.planner == "async":
            taken = self._planner.take_planning_stats()
            stats = self._array("stats")
            stats[STAT_PLANNING_TD] += taken[STAT_PLANNING_TD]
            stats[STAT_PLANNING_UPDATES] += taken[STAT_PLANNING_UPDATES]

    def _stop_planner(self, graceful: bool = True) -> None:
        planner, self._planner = getattr(self, "_planner", None), None
        if planner is not None:
            planner.close(graceful)

    def close(self) -> None:
        """Stop the planner process, if one runs (a later ``learn()`` starts a new one); see the base class."""
        self._stop_planner()

    def _planning_concurrently(self) -> bool:
        return self._planner is not None and self.planner == "async" and self._planner.learning

    def planning_statistics(self, reset: bool = True) -> tuple[int, float]:
        self._fold_planner_stats()
        return super().planning_statistics(reset)

    def dump_logs(self) -> None:
        """The base class's logs, plus the planner process's (updates per real step, lag, the learner's waits)."""
        if self._planner is not None and self._planner.learning:
            for key, value in self._planner.statistics().items():
                self.logger.record(key, value)
        super().dump_logs()

    def save(self, path: Any, exclude: Any = None, include: Any = None) -> None:
        """Save the model (see the base class); an async planner is paused meanwhile, so the file is one moment's."""
        with self._planner_paused():
            super().save(path, exclude=exclude, include=include)

    @contextlib.contextmanager
    def _planner_paused(self) -> Iterator[None]:
        planner = self._planner if self._planning_concurrently() else None
        if planner is None:
            yield
            return
        planner.pause()
        try:
            yield
        finally:
            planner.resume()

    def _snapshot(self, prefix: str, kind: type[ComponentT]) -> ComponentT:
        """The component itself, or a copy taken with the planner paused while an async planner changes it."""
        component = self._component(prefix, kind)
        if not self._planning_concurrently():
            return component
        with self._planner_paused():
            arrays = {name: array.copy() for name, array in component.arrays().items()}
        return kind.from_arrays(arrays, copy=False, validate=False, **component.config)
