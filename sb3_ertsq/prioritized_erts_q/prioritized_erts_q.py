"""PrioritizedERTSQ: ERTS-Q planning by prioritized sweeping on the tree model (the paper's future work)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.type_aliases import GymEnv

from sb3_ertsq.common.chunks import chunk_step
from sb3_ertsq.common.policies import TabularPolicy
from sb3_ertsq.common.schedules import Schedule
from sb3_ertsq.core.structs import make_struct
from sb3_ertsq.core.validation import check_int, check_real
from sb3_ertsq.erts_q.erts_q import ERTSQ
from sb3_ertsq.planning.tree_algorithm import DEFAULT_PLANNER, TABLE_I_STATE_VARIANCE_IN_RANGES
from sb3_ertsq.prioritized_erts_q.priority_queue import ARRAY_NAMES as QUEUE_ARRAYS
from sb3_ertsq.prioritized_erts_q.priority_queue import SIZE, PriorityQueueArrays, heap_problems, new_heap
from sb3_ertsq.prioritized_erts_q.sweeping import (
    HYPERPARAMETERS,
    N_SWEEP_STATS,
    SWEEP_POPS,
    SWEEP_PUSHES,
    PrioritizedPlanningArrays,
    prioritized_step,
)
from sb3_ertsq.representation.uniform_grid import Bounds

# its step runs in chunks too (sb3_ertsq.common.chunks)
chunk_step(PrioritizedPlanningArrays, prioritized_step)

MAX_PREDECESSORS_PER_CELL = 1024


class PrioritizedERTSQ(ERTSQ):
    """ERTS-Q with prioritized sweeping on the tree model: the paper's future work (section 5), after Moore &
    Atkeson (1993) and Sutton & Barto (2018, section 8.4).

    Everything of :class:`sb3_ertsq.ERTSQ` (Q-learning on discrete(i_t), the tree model, I_R, T planning updates
    per real step), except where the planning updates start: from a priority queue of (state of I_R, action) pairs
    ordered by the size of the update they would make. A real step queues its own pair with its |δ|; each planning
    step pops the largest pair, updates it from the tree's prediction (eq. 14-17) and queues the pairs that led
    into its cell (filed from real transitions, checked against the tree's prediction) whose update would now
    exceed θ. When the queue is empty, planning uses eq. 13 as ERTS-Q does (docs/prioritized-sweeping.md).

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
    :param exploration_weight: λ of eq. 13, in [0, 1] (eq. 13 says [0, 0.5); Table III uses 0.9)
    :param unvisited_count: ν of eq. 13, standing in for a zero planning count C_Node(i,a), in [0, 1)
    :param delta_q_scale: ``"absolute"``: |ΔQ| in reward units, as eq. 13 writes it; ``"relative"``: |ΔQ(s, a)| over
        max_b |ΔQ(s, b)|, so that λ means the same whatever the env's reward scale (our extension; docs/paper-notes.md)
    :param delta_q: what ΔQ(s, a) of eq. 13 is: ``"predicted"`` (the default), |δ| of the update the tree model's
        prediction for (i_t, a) would make now; ``"latest"``, |δ| of the pair's latest update, real or simulated (the
        default before docs/study.md: 1.3-1.6x faster per step, more episodes to learn); ``"accumulated"``, |δ| of its
        real updates summed since it was last planned (planning it resets the sum)
    :param planning_counts: where C_Node(i) and C_Node(i,a) of eq. 13 are counted: ``"leaf"``, the leaf holding
        i_t; ``"cell"``, the cell discrete(i_t) (one more (S, 1 + A) table)
    :param exploration_log: the bonus's logarithm: ``"log"``, log C as eq. 13 writes it (no bonus while C <= 1);
        ``"log1p"``, log(1 + C) (a bonus from the first planning update on)
    :param priority_threshold: θ: a pair is queued when the update it would make, |r̄ + γ max Q(s') − Q(s, a)|,
        exceeds it (Sutton & Barto's θ), in [0, inf)
    :param predecessors_per_cell: how many (state, action) pairs that led into a cell it keeps, newest first, in
        [1, 1024]
    :param split_rule: ``"aom"`` (eq. 7), ``"mor"`` (eq. 19) or ``"uss"`` (eq. 20)
    :param model_memory: the most samples the tree keeps (a FIFO ring; leaf statistics cover the stored ones)
    :param state_memory: the most distinct states I_R keeps (a reservoir sample once full)
    :param max_leaves: the tree stops splitting at this many leaves
    :param planner: only ``"inline"``: the queue is written by the real step and read by planning in one loop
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

    step_struct = PrioritizedPlanningArrays
    hyperparameter_record = HYPERPARAMETERS
    planner_modes = ("inline",)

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
        exploration_weight: float = 0.3,
        unvisited_count: float = 0.5,
        delta_q_scale: str = "absolute",
        delta_q: str = "predicted",
        planning_counts: str = "leaf",
        exploration_log: str = "log",
        priority_threshold: float = 1e-4,
        predecessors_per_cell: int = 8,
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
        self.priority_threshold = check_real("priority_threshold", priority_threshold, 0.0, float("inf"))
        self.predecessors_per_cell = check_int("predecessors_per_cell", predecessors_per_cell, 1, MAX_PREDECESSORS_PER_CELL)
        if planner not in self.planner_modes:
            raise ValueError(
                f"PrioritizedERTSQ plans inline only, got planner={planner!r}: its priority queue is written by every "
                "real step and read by every planning update, so a planner process would wait on the learner at each "
                "step (use planner='inline')"
            )
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            gamma=gamma,
            exploration_rate=exploration_rate,
            exploration_fraction=exploration_fraction,
            exploration_initial_eps=exploration_initial_eps,
            exploration_final_eps=exploration_final_eps,
            planning_steps=planning_steps,
            sample_threshold=sample_threshold,
            state_variance_threshold=state_variance_threshold,
            reward_variance_threshold=reward_variance_threshold,
            terminal_variance_threshold=terminal_variance_threshold,
            state_variance_units=state_variance_units,
            exploration_weight=exploration_weight,
            unvisited_count=unvisited_count,
            delta_q_scale=delta_q_scale,
            delta_q=delta_q,
            planning_counts=planning_counts,
            exploration_log=exploration_log,
            split_rule=split_rule,
            model_memory=model_memory,
            state_memory=state_memory,
            max_leaves=max_leaves,
            planner=planner,
            planner_window=planner_window,
            planner_timeout=planner_timeout,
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

    def _setup_learner_state(self) -> None:
        super()._setup_learner_state()
        heap = new_heap(self.state_memory * self.n_actions)
        for name, array in heap.items():
            self.learner_state.add(f"queue_{name}", array)
        self.learner_state.add("predecessors", np.full((self.grid.n_cells, self.predecessors_per_cell), -1, dtype=np.int64))
        self.learner_state.add("predecessor_count", np.zeros(self.grid.n_cells, dtype=np.int64))
        self.learner_state.add("sweep_stats", np.zeros(N_SWEEP_STATS, dtype=np.int64))

    def _other_array_bytes(self) -> dict[str, int]:
        keys = self.state_memory * self.n_actions
        return {
            **super()._other_array_bytes(),
            f"the priority queue (state_memory x actions = {keys} keys)": 24 * keys,
            f"predecessors (cells x predecessors_per_cell={self.predecessors_per_cell})": 8
            * self.grid.n_cells
            * (self.predecessors_per_cell + 1),
        }

    def _learner_state_problems(self, learner_state: dict[str, np.ndarray]) -> list[str]:
        problems = super()._learner_state_problems(learner_state)
        names = ("queue_keys", "queue_priorities", "queue_position", "queue_meta")
        if all(name in learner_state for name in names):
            problems += heap_problems(*(learner_state[name] for name in names))
        predecessors = learner_state.get("predecessors")
        if predecessors is not None and np.any(predecessors >= self.state_memory * self.n_actions):
            problems.append("predecessors name (state, action) keys outside I_R")
        return problems

    def _step_kernel(self) -> Callable[..., int]:
        return prioritized_step

    def _hyperparameters(self) -> dict[str, Any]:
        return {**super()._hyperparameters(), "priority_threshold": self.priority_threshold}

    def _transient_kernel_arrays(self) -> dict[str, np.ndarray]:
        # the queue's four buffers as the heap's StructRef
        queue = {name: self.learner_state.view(f"queue_{name}") for name in QUEUE_ARRAYS}
        return {**super()._transient_kernel_arrays(), "queue": make_struct(PriorityQueueArrays, queue)}

    @property
    def queue_size(self) -> int:
        """The (state, action) pairs queued for planning now."""
        return int(self.learner_state.view("queue_meta")[SIZE])

    @property
    def sweep_counts(self) -> dict[str, int]:
        """Planning updates drawn from the queue, and pairs queued (or raised), since the model was built."""
        stats = self.learner_state.view("sweep_stats")
        return {"pops": int(stats[SWEEP_POPS]), "pushes": int(stats[SWEEP_PUSHES])}
