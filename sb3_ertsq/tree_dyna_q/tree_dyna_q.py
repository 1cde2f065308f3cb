from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch as th
from stable_baselines3.common.type_aliases import GymEnv

from sb3_ertsq.common.policies import TabularPolicy
from sb3_ertsq.common.schedules import Schedule
from sb3_ertsq.planning.tree_algorithm import DEFAULT_PLANNER, TABLE_I_STATE_VARIANCE_IN_RANGES, TreeModelAlgorithm
from sb3_ertsq.planning.tree_planning import DELTA_Q_LATEST, RANDOM_ACTION
from sb3_ertsq.representation.uniform_grid import Bounds


class TreeDynaQ(TreeModelAlgorithm):
    """Tree-based Dyna-Q (Hwang, Jiang & Chen, the paper's ref. [27]): the tree model of section 3.2 with planning
    from uniformly random actions.

    Q-learning on discrete(i_t) (eq. 3); a tree model over the continuous states learns the mean state variation and
    reward per leaf and action (section 3.2, Algorithm 3); after each real step, T planning updates start from states
    drawn from I_R, take a uniformly random action, predict i_{t+1} = i_t + μ (eq. 17) and apply eq. 3 to the
    simulated experience. Identical to :class:`sb3_ertsq.ERTSQ` except for the planning action, which ERTS-Q chooses
    with the action-selection function of eq. 13. The defaults are the library's defaults, the same for every
    algorithm (docs/algorithms.md); the paper's settings per env (Tables I and III) are
    ``paper_hyperparams("treedynaq", env_id)`` of :mod:`sb3_ertsq.experiment`, from
    ``sb3_ertsq/hyperparams/treedynaq.yml``.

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
        """The planning action of Algorithm 4, step 3, as the record's fields: uniformly random (ref. [27])."""
        return {
            "planning_action": RANDOM_ACTION,
            "exploration_weight": 0.0,
            "unvisited_count": 0.0,
            "delta_q": DELTA_Q_LATEST,
            "relative_delta_q": False,
            "counts_per_cell": False,
            "log1p": False,
        }
