# Tree-based Dyna-Q, ref. [27]: the tree model with uniformly random planning actions.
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

MazeEnv-v0:
  policy: TabularPolicy
  n_timesteps: 500000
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

# begin: tuned Acrobot-v1
# Tuned by scripts/tune_classic_control.py (commit 237f78a + uncommitted changes): 30 trials of sb3-ertsq sweep
# (TPE after 10 random, median pruner, trial seeds 0-29), 100,000 steps each;
# best: trial 25 (seed 25), mean greedy return -342.6 over 5 episodes. Evaluated on other seeds in docs/classic-control.md.
Acrobot-v1:
  policy: TabularPolicy
  learning_rate: 0.06857519532808334
  gamma: 0.9
  exploration_rate: 0.032086864842320165
  planning_steps: 2
  sample_threshold: 20
  state_variance_threshold: 2.224527091588614e-05
  reward_variance_threshold: 0.21961125272723775
  terminal_variance_threshold: 0.01
  bins: 10
  n_timesteps: 100000
# end: tuned Acrobot-v1

# begin: tuned MountainCar-v0
# Tuned by scripts/tune_classic_control.py (commit 237f78a + uncommitted changes): 30 trials of sb3-ertsq sweep
# (TPE after 10 random, median pruner, trial seeds 0-29), 120,000 steps each;
# best: trial 4 (seed 4), mean greedy return -119.0 over 5 episodes. Evaluated on other seeds in docs/classic-control.md.
MountainCar-v0:
  policy: TabularPolicy
  learning_rate: 0.09814605927478444
  gamma: 0.9
  exploration_rate: 0.02228563812562066
  planning_steps: 10
  sample_threshold: 20
  state_variance_threshold: 1.3820585799815442e-06
  reward_variance_threshold: 4.289732076754753
  terminal_variance_threshold: 0.01
  bins: 40
  n_timesteps: 120000
# end: tuned MountainCar-v0

# begin: tuned CartPole-v1
# Tuned by scripts/tune_classic_control.py (commit 237f78a + uncommitted changes): 30 trials of sb3-ertsq sweep
# (TPE after 10 random, median pruner, trial seeds 0-29), 50,000 steps each;
# best: trial 2 (seed 2), mean greedy return 329.4 over 5 episodes. Evaluated on other seeds in docs/classic-control.md.
CartPole-v1:
  policy: TabularPolicy
  bounds: [[-2.4, -3.0, -0.21, -3.5], [2.4, 3.0, 0.21, 3.5]]
  learning_rate: 0.6420096830580372
  gamma: 0.9
  exploration_rate: 0.042864208436229866
  planning_steps: 2
  sample_threshold: 20
  state_variance_threshold: 0.000376016243695635
  reward_variance_threshold: 0.004432855539309694
  terminal_variance_threshold: null
  bins: 8
  n_timesteps: 50000
# end: tuned CartPole-v1
