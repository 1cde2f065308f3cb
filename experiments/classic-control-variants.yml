# ERTS-Q's library defaults on gymnasium's classic control against each change of issue 14 undone or switched, one
# at a time (what docs/classic-control.md calls the variants), on the budgets of experiments/classic-control.yml
# and its first 5 seeds. The defaults themselves are the ertsq-defaults rows there.
#   sb3-ertsq experiment run experiments/classic-control-variants.yml --out experiments/results/classic-control-variants --workers 2
name: classic-control-variants
description: >-
  ERTS-Q with the library defaults and with one change of issue 14 undone or switched at a time, on MountainCar-v0,
  Acrobot-v1 and CartPole-v1 at SB3 DQN's budgets, seeds 1000-1004, greedy return of 10 episodes.
# 5 of classic-control.yml's 20 seeds: ERTS-Q learns Acrobot-v1 at ~10k steps/s, so the 20 seeds' 540 runs take
# about 40 minutes on two cores, more than the session that ran this had; the first 5 take a quarter.
seeds: {first: 1000, count: 5}
tuning_seeds: {first: 0, count: 30}
envs:
  MountainCar-v0: {steps: 120000, evaluation_episodes: 10}
  Acrobot-v1: {steps: 100000, evaluation_episodes: 10}
  CartPole-v1:
    steps: 50000
    evaluation_episodes: 10
    settings: {bounds: [[-2.4, -3.0, -0.21, -3.5], [2.4, 3.0, 0.21, 3.5]]}
methods:
  ertsq-defaults: {algo: ertsq, hyperparams: defaults, label: the library defaults}
  ertsq-old-defaults:
    algo: ertsq
    hyperparams: defaults
    overrides:
      {learning_rate: 0.7, gamma: 0.8, exploration_rate: 0.05, state_variance_threshold: 0.032411465,
       state_variance_units: cells, terminal_variance_threshold: null}
    label: "before issue 14: Table I's β, γ, ε, σ²_sth in grid cells, no condition 4"
  ertsq-no-terminal-split:
    {algo: ertsq, hyperparams: defaults, overrides: {terminal_variance_threshold: null}, label: condition 4 off}
  ertsq-cells-units:
    algo: ertsq
    hyperparams: defaults
    overrides: {state_variance_units: cells, state_variance_threshold: 0.032411465}
    label: σ²_sth = 0.032411465 in grid cells
  ertsq-dqn-exploration:
    algo: ertsq
    hyperparams: defaults
    overrides: {exploration_fraction: 0.1, exploration_final_eps: 0.05}
    label: "ε from 1 to 0.05 over the first 10% (DQN's schedule)"
  ertsq-relative-delta-q:
    {algo: ertsq, hyperparams: defaults, overrides: {delta_q_scale: relative}, label: "|ΔQ| relative in eq. 13"}
  ertsq-planning-0: {algo: ertsq, hyperparams: defaults, overrides: {planning_steps: 0}, label: "T = 0"}
  ertsq-planning-2: {algo: ertsq, hyperparams: defaults, overrides: {planning_steps: 2}, label: "T = 2"}
  ertsq-latest:
    {algo: ertsq, hyperparams: defaults, overrides: {delta_q: latest}, label: "ΔQ latest, the default before docs/study.md"}
reference: ertsq-defaults
final_episodes: 20
