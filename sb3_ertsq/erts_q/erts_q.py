from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch as th
from stable_baselines3.common.type_aliases import GymEnv

from sb3_ertsq.common.policies import TabularPolicy
from sb3_ertsq.common.schedules import Schedule
from sb3_ertsq.core.validation import check_choice, check_real
from sb3_ertsq.planning.tree_algorithm import DEFAULT_PLANNER, TABLE_I_STATE_VARIANCE_IN_RANGES, TreeModelAlgorithm
from sb3_ertsq.planning.tree_planning import DELTA_Q_ACCUMULATED, DELTA_Q_LATEST, DELTA_Q_PREDICTED, EQ13_ACTION
from sb3_ertsq.representation.uniform_grid import Bounds

# delta_q_scale=: |ΔQ| as eq. 13 writes it, or relative to the state's largest (scale-free)
DELTA_Q_SCALES = ("absolute", "relative")
# The readings of eq. 13 (docs/paper-notes.md, docs/study.md). delta_q=: what ΔQ(s, a) is: |δ| of the pair's latest
# update, real or simulated; |δ| of its real updates summed since it was last planned; |δ| that the tree model's
# prediction for (i_t, a) would give now. planning_counts=: C counted per leaf of the tree or per cell of discrete(·).
# exploration_log=: log C (no bonus while C <= 1) or log(1 + C).
DELTA_Q_READINGS = {"latest": DELTA_Q_LATEST, "accumulated": DELTA_Q_ACCUMULATED, "predicted": DELTA_Q_PREDICTED}
PLANNING_COUNTS = ("leaf", "cell")
EXPLORATION_LOGS = ("log", "log1p")


class ERTSQ(TreeModelAlgorithm):
    """ERTS-Q: experience replay based on a tree structure with Q-learning (Jiang, Hwang & Lin) — Algorithms 2-4.

    Q-learning on discrete(i_t) (eq. 3); a tree model over the continuous states learns the mean state variation and
    reward per leaf and action (section 3.2, Algorithm 3); after each real step, T planning updates start from states
    drawn from I_R, pick the action with the action-selection function of eq. 13, predict i_{t+1} = i_t + μ (eq. 17)
    and apply eq. 3 to the simulated experience. ΔQ of eq. 13 is, by default, the magnitude of the TD error that the
    tree's prediction for (i_t, a) would give now: of the readings ``delta_q``, ``planning_counts`` and
    ``exploration_log`` select, the one under which eq. 13 beats random planning actions on seeds no choice used
    (docs/study.md).
    The defaults are the library's defaults, the same for every algorithm (docs/algorithms.md); the paper's settings
    per env (Tables I and III) are ``paper_hyperparams("ertsq", env_id)`` of :mod:`sb3_ertsq.experiment`, from
    ``sb3_ertsq/hyperparams/ertsq.yml``.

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
    :param split_rule: ``"aom"`` (eq. 7), ``"mor"`` (eq. 19) or ``"uss"`` (eq. 20)
    :param model_memory: the most samples the tree keeps (a FIFO ring; leaf statistics cover the stored ones)
    :param state_memory: the most distinct states I_R keeps (a reservoir sample once full)
    :param max_leaves: the tree stops splitting at this many leaves
    :param planner: ``"inline"``, ``"lockstep"`` or ``"async"``: where the tree model, I_R and planning run
        (:class:`~sb3_ertsq.planning.tree_algorithm.TreeModelAlgorithm`, docs/planner.md)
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
        self.exploration_weight = check_real("exploration_weight", exploration_weight, 0.0, 1.0)
        self.unvisited_count = check_real("unvisited_count", unvisited_count, 0.0, 1.0, high_open=True)
        self.delta_q_scale = check_choice("delta_q_scale", delta_q_scale, DELTA_Q_SCALES)
        self.delta_q = check_choice("delta_q", delta_q, tuple(DELTA_Q_READINGS))
        self.planning_counts = check_choice("planning_counts", planning_counts, PLANNING_COUNTS)
        self.exploration_log = check_choice("exploration_log", exploration_log, EXPLORATION_LOGS)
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

    def _planning_rule(self) -> dict[str, Any]:
        """The planning action of Algorithm 4, step 3, as the record's fields: eq. 13 with this model's reading."""
        return {
            "planning_action": EQ13_ACTION,
            "exploration_weight": self.exploration_weight,
            "unvisited_count": self.unvisited_count,
            "delta_q": DELTA_Q_READINGS[self.delta_q],
            "relative_delta_q": self.delta_q_scale == "relative",
            "counts_per_cell": self.planning_counts == "cell",
            "log1p": self.exploration_log == "log1p",
        }
