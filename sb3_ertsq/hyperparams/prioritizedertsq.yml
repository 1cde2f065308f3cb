# PrioritizedERTSQ: ERTS-Q planning by prioritized sweeping (docs/prioritized-sweeping.md).
# ERTS-Q's settings (Tables I and III) plus θ = priority_threshold; predecessors_per_cell is the default (8).
# The paper's settings per env in rl-zoo3's format (docs/zoo.md): policy, n_timesteps, and constructor kwargs.
# MountainCarEnv-v0: Table I; MazeEnv-v0: Table III. bins: the Q grid of discrete(.) (docs/paper-notes.md).

MountainCarEnv-v0:
  policy: TabularPolicy
  n_timesteps: 200000
  learning_rate: 0.7
  gamma: 0.8
  exploration_rate: 0.05
  bins: [40, 40]
  planning_steps: 5
  sample_threshold: 10
  state_variance_threshold: 0.032411465
  state_variance_units: cells
  terminal_variance_threshold: null
  reward_variance_threshold: 0.01
  exploration_weight: 0.3
  priority_threshold: 0.0001

MazeEnv-v0:
  policy: TabularPolicy
  n_timesteps: 300000
  learning_rate: 0.9
  gamma: 0.85
  exploration_rate: 0.3
  bins: [60, 60]
  planning_steps: 15
  sample_threshold: 15
  state_variance_threshold: 0.3
  state_variance_units: cells
  terminal_variance_threshold: null
  reward_variance_threshold: 20.0
  exploration_weight: 0.9
  priority_threshold: 0.0001
