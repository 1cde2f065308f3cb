"""The base class of ERTSQ, TreeDynaQ and PrioritizedERTSQ: Q-learning plus the tree model of section 3.2, I_R, and
T planning updates per real step (:mod:`sb3_ertsq.planning.tree_planning`), inline or in a planner process
(:class:`~sb3_ertsq.planning.process.session.PlannerSession`).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from typing import Any, ClassVar

import numpy as np
import torch as th
from stable_baselines3.common.type_aliases import GymEnv

from sb3_ertsq.common.base_class import ComponentT, TabularAlgorithm
from sb3_ertsq.common.chunks import chunk_step
from sb3_ertsq.common.policies import TabularPolicy
from sb3_ertsq.common.schedules import Schedule
from sb3_ertsq.core.faults import DESCRIPTIONS, OK, NonFiniteValueError
from sb3_ertsq.core.rng import seed_state
from sb3_ertsq.core.validation import MAX_PLANNING_STEPS, check_choice, check_int, check_real
from sb3_ertsq.models.component import ModelComponent
from sb3_ertsq.models.state_memory import StateMemory
from sb3_ertsq.models.tree.layout import N_PARAMS_FIXED, SPLIT_RULES
from sb3_ertsq.models.tree.model import TreeModel
from sb3_ertsq.planning.process import kernels as pk
from sb3_ertsq.planning.process.planner import PlannerProcess
from sb3_ertsq.planning.process.session import PlannerSession
from sb3_ertsq.planning.tree_partition import TreePartition
from sb3_ertsq.planning.tree_planning import (
    HYPERPARAMETERS,
    TreePlanningArrays,
    tree_planning_step,
)
from sb3_ertsq.representation.base import Representation
from sb3_ertsq.representation.factory import REPRESENTATIONS
from sb3_ertsq.representation.uniform_grid import Bounds
from sb3_ertsq.vec_env.transitions import TransitionSource
from sb3_ertsq.vec_env.util import describe_env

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


# the tree methods' step, and the learner's with a planner process, run in chunks too (sb3_ertsq.common.chunks)
chunk_step(TreePlanningArrays, tree_planning_step)
chunk_step(pk.ProcessLearnerArrays, pk.learner_step)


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
    :param bins: cells per state dimension of discrete(·); None uses the env's ``default_bins``, else 10
    :param bounds: ``(low, high)`` of the grid and of the tree's root, overriding the observation bounds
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

    step_struct: ClassVar[type] = TreePlanningArrays
    hyperparameter_record: ClassVar[np.dtype] = HYPERPARAMETERS
    models_continuous_state: ClassVar[bool] = True  # the tree splits the continuous state: discrete spaces refused
    # where this class can plan (PrioritizedERTSQ: inline only)
    planner_modes: tuple[str, ...] = PLANNER_MODES
    q_representations = REPRESENTATIONS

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
        self._session: PlannerSession | None = None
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
            trace_decay=trace_decay,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=_init_setup_model,
        )

    def q_representation(self) -> Representation:
        kwargs = self.policy_kwargs or {}
        if kwargs.get("representation") != "tree_partition":
            return super().q_representation()
        if kwargs.get("representation_kwargs"):
            given = kwargs["representation_kwargs"]
            raise ValueError(f"the tree partition takes no representation_kwargs (max_leaves sizes it), got {given}")
        if self.planner != "inline":
            raise ValueError(
                f"Q on the tree's partition needs planner='inline' (a planner process changes the partition while the "
                f"learner reads it), got planner={self.planner!r}"
            )
        return TreePartition(self.max_leaves, self.grid.n_dims)

    def _bind_representation(self) -> None:
        representation = self.policy.q_representation
        if isinstance(representation, TreePartition):
            tree = self._component("tree", TreeModel)
            representation.bind(tree.node_int, tree.node_float)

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
        n_dims = self.grid.n_dims
        return {
            # derived state: the leaf cache starts at the root on every learn() call and is never saved
            "leaf_cache": np.zeros(self.state_memory, dtype=np.int64),
            "mu": np.zeros(n_dims),
            "next_point": np.zeros(n_dims),
            "predicted_delta_q": np.zeros(self.n_actions),
            "predicted_targets": np.zeros(self.n_actions),
            "predicted_cells": np.zeros(self.n_actions, dtype=np.int64),
        }

    # ------------------------------------------------------------------ the record and the step
    def _hyperparameters(self) -> dict[str, Any]:
        """The tree methods' record (sb3_ertsq.planning.tree_planning): T, β, γ, ε, the planning action and eq. 13's
        reading (:meth:`_planning_rule`), and the planner process's window and mode."""
        planner = self._session.planner if self._session is not None else None
        return {
            "planning_steps": self.planning_steps,
            **super()._hyperparameters(),
            **self._planning_rule(),
            "planner_window": 0 if planner is None else planner.window,
            "lockstep": self.planner == "lockstep",
        }

    def _planning_rule(self) -> dict[str, Any]:
        """The planning action of Algorithm 4, step 3, as the record's fields (``planning_action``, eq. 13's λ, ν and
        reading): what tells ERTS-Q and tree-based Dyna-Q apart."""
        raise NotImplementedError

    def _step_kernel(self) -> Callable[..., int]:
        return tree_planning_step

    # ------------------------------------------------------------------ the planner process (planner != "inline")
    def _place_arrays(self) -> None:
        if self._session is not None:
            self._session.stop()
        self._session = None
        if self.planner == "inline":
            return
        # the Q-table and every learned array in one shared block that the planner process maps too
        session = PlannerSession(self.planner, {"q_table": self.policy.q_table, **self.learner_state.views()})
        self.policy.arrays.register_buffer("q_table", th.from_numpy(session.arrays["q_table"]))
        self.policy.q_table = session.arrays["q_table"]
        for name in self.learner_state.views():
            self.learner_state.register_buffer(name, th.from_numpy(session.arrays[name]))
        self._session = session

    def _bind_kernel(
        self, source: TransitionSource, state: np.ndarray, cell: np.ndarray, actions: np.ndarray
    ) -> Callable[[], int]:
        session = self._session
        if session is None:
            return super()._bind_kernel(source, state, cell, actions)
        try:
            planner = session.start(
                source.n_envs,
                self._component("tree", TreeModel),
                self._component("recorded_states", StateMemory),
                self.grid,
                self.policy.q_representation,
                self.hyperparameter_record,
                self.planner_window,
                self.planner_timeout,
                # async plans from its own PRNG stream (lockstep shares the learner's)
                seed_state(None if self.seed is None else self.seed + 0x5EED),
            )
            # the record both processes read: refreshed schedules are written there too
            self._record = planner.record
            self._refresh_record()
            return session.bind(self._step_values(source, state, cell, actions), self.planner_timeout)
        except BaseException as error:
            self._learning_failed(error)
            raise

    @property
    def planner_process(self) -> PlannerProcess | None:
        """The running planner process (its ``pid``, its statistics), or None: inline, or not started yet (it starts on
        the first ``learn()``) or stopped (``close()``)."""
        return self._session.planner if self._session is not None else None

    def _step_status(self, status: int, source: TransitionSource, cell: np.ndarray, actions: np.ndarray) -> None:
        if self._session is not None:
            status = self._session.resolve(status)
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
        return bool(self._planning_rule()["counts_per_cell"])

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
        session = self._session
        if session is None:
            return
        try:
            fault = session.end()
        except BaseException as error:
            self._learning_failed(error)
            raise
        session.fold_statistics(self._array("stats"))
        if fault:
            self._learning_failed(None)
            raise NonFiniteValueError(f"{describe_env(self.env)}: the planner refused {DESCRIPTIONS[fault]}")

    def _learning_failed(self, error: BaseException | None) -> None:
        # Ctrl-C, a fault or a planner error: leave no process behind (the arrays stay in the learner's block), and
        # mend what a planner that died mid-update may have left half-changed
        if self._session is not None:
            tree, memory = self._component("tree", TreeModel), self._component("recorded_states", StateMemory)
            self._session.fail(error, self._array("stats"), tree, memory)

    def close(self) -> None:
        """Stop the planner process, if one runs (a later ``learn()`` starts a new one); see the base class."""
        if self._session is not None:
            self._session.stop()

    def _planning_concurrently(self) -> bool:
        return self._session is not None and self._session.concurrent

    def planning_statistics(self, reset: bool = True) -> tuple[int, float]:
        if self._session is not None:
            self._session.fold_statistics(self._array("stats"))
        return super().planning_statistics(reset)

    def dump_logs(self) -> None:
        """The base class's logs, plus the planner process's (updates per real step, lag, the learner's waits)."""
        if self._session is not None:
            for key, value in self._session.statistics().items():
                self.logger.record(key, value)
        super().dump_logs()

    def save(self, path: Any, exclude: Any = None, include: Any = None) -> None:
        """Save the model (see the base class); an async planner is paused meanwhile, so the file is one moment's."""
        if self._session is None:
            super().save(path, exclude=exclude, include=include)
            return
        with self._session.paused():
            super().save(path, exclude=exclude, include=include)

    def _snapshot(self, prefix: str, kind: type[ComponentT]) -> ComponentT:
        """The component itself, or a copy taken with the planner paused while an async planner changes it."""
        component = self._component(prefix, kind)
        if self._session is None or not self._session.concurrent:
            return component
        with self._session.paused():
            arrays = {name: array.copy() for name, array in component.arrays().items()}
        return kind.from_arrays(arrays, copy=False, validate=False, **component.config)
