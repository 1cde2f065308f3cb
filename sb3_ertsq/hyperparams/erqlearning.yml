# Q-learning with experience replay, ref. [18]; replacement: time | reward.
# The paper's settings per env in rl-zoo3's format (docs/zoo.md): policy, n_timesteps, and constructor kwargs.
# MountainCarEnv-v0: Table I; MazeEnv-v0: Table III. bins: the Q grid of discrete(.) (docs/paper-notes.md).

MountainCarEnv-v0:
  policy: TabularPolicy
  n_timesteps: 300000
  learning_rate: 0.7
  gamma: 0.8
  exploration_rate: 0.05
  bins: [40, 40]
  planning_steps: 5
  buffer_size: 10_000
  replacement: time

MazeEnv-v0:
  policy: TabularPolicy
  n_timesteps: 1000000
  learning_rate: 0.9
  gamma: 0.85
  exploration_rate: 0.3
  bins: [60, 60]
  planning_steps: 15
  buffer_size: 10_000
  replacement: time

# begin: tuned Acrobot-v1
# Tuned by scripts/tune_classic_control.py (commit 237f78a + uncommitted changes): 30 trials of sb3-ertsq sweep
# (TPE after 10 random, median pruner, trial seeds 0-29), 100,000 steps each;
# best: trial 15 (seed 15), mean greedy return -325.4 over 5 episodes. Evaluated on other seeds in docs/classic-control.md.
Acrobot-v1:
  policy: TabularPolicy
  learning_rate: 0.15840877126858777
  gamma: 0.85
  exploration_rate: 0.1836005006961364
  planning_steps: 5
  buffer_size: 10000
  replacement: time
  bins: 6
  n_timesteps: 100000
# end: tuned Acrobot-v1

# begin: tuned MountainCar-v0
# Tuned by scripts/tune_classic_control.py (commit 237f78a + uncommitted changes): 30 trials of sb3-ertsq sweep
# (TPE after 10 random, median pruner, trial seeds 0-29), 120,000 steps each;
# best: trial 20 (seed 20), mean greedy return -115.2 over 5 episodes. Evaluated on other seeds in docs/classic-control.md.
MountainCar-v0:
  policy: TabularPolicy
  learning_rate: 0.06845332923522589
  gamma: 0.85
  exploration_rate: 0.04228085006007581
  planning_steps: 10
  buffer_size: 100000
  replacement: reward
  bins: 20
  n_timesteps: 120000
# end: tuned MountainCar-v0

# begin: tuned CartPole-v1
# Tuned by scripts/tune_classic_control.py (commit 237f78a + uncommitted changes): 30 trials of sb3-ertsq sweep
# (TPE after 10 random, median pruner, trial seeds 0-29), 50,000 steps each;
# best: trial 8 (seed 8), mean greedy return 236.4 over 5 episodes. Evaluated on other seeds in docs/classic-control.md.
CartPole-v1:
  policy: TabularPolicy
  bounds: [[-2.4, -3.0, -0.21, -3.5], [2.4, 3.0, 0.21, 3.5]]
  learning_rate: 0.07782284326259992
  gamma: 0.9
  exploration_rate: 0.09574936382532405
  planning_steps: 2
  buffer_size: 10000
  replacement: time
  bins: 8
  n_timesteps: 50000
# end: tuned CartPole-v1

# begin: tuned Blackjack-v1
# Tuned by scripts/toy_text.py tune (commit 27beb7a8 + uncommitted changes): 20 trials of sb3-ertsq sweep
# (TPE after 8 random, median pruner, trial seeds 0-19), 200,000 steps each; best: trial 16 (seed 16),
# mean greedy return -0.0482 over 10000 episodes. Evaluated on other seeds in docs/toy-text.md.
Blackjack-v1:
  policy: TabularPolicy
  learning_rate: 0.05134685232251812
  gamma: 0.9
  exploration_rate: 0.026378053799338188
  planning_steps: 2
  buffer_size: 100000
  replacement: reward
  n_timesteps: 200000
# end: tuned Blackjack-v1

# begin: tuned FrozenLake8x8-v1
# Tuned by scripts/toy_text.py tune (commit 27beb7a8 + uncommitted changes): 20 trials of sb3-ertsq sweep
# (TPE after 8 random, median pruner, trial seeds 0-19), 300,000 steps each; best: trial 5 (seed 5),
# mean greedy return 0.736 over 500 episodes. Evaluated on other seeds in docs/toy-text.md.
FrozenLake8x8-v1:
  policy: TabularPolicy
  learning_rate: 0.0617635443728906
  gamma: 0.95
  exploration_rate: 0.04149630187130311
  planning_steps: 2
  buffer_size: 100000
  replacement: reward
  n_timesteps: 300000
# end: tuned FrozenLake8x8-v1

# begin: tuned FrozenLake-v1
# Tuned by scripts/toy_text.py tune (commit 27beb7a8 + uncommitted changes): 20 trials of sb3-ertsq sweep
# (TPE after 8 random, median pruner, trial seeds 0-19), 100,000 steps each; best: trial 5 (seed 5),
# mean greedy return 0.745 over 1000 episodes. Evaluated on other seeds in docs/toy-text.md.
FrozenLake-v1:
  policy: TabularPolicy
  learning_rate: 0.25183695643518417
  gamma: 0.99
  exploration_rate: 0.056945854898249194
  planning_steps: 1
  buffer_size: 10000
  replacement: time
  n_timesteps: 100000
# end: tuned FrozenLake-v1

# begin: tuned Taxi-v4
# Tuned by scripts/toy_text.py tune (commit 27beb7a8 + uncommitted changes): 20 trials of sb3-ertsq sweep
# (TPE after 8 random, median pruner, trial seeds 0-19), 100,000 steps each; best: trial 19 (seed 19),
# mean greedy return 9.85 over 20 episodes. Evaluated on other seeds in docs/toy-text.md.
Taxi-v4:
  policy: TabularPolicy
  learning_rate: 0.09303214938559945
  gamma: 0.99
  exploration_rate: 0.01665128687932178
  planning_steps: 2
  buffer_size: 1000
  replacement: time
  n_timesteps: 100000
# end: tuned Taxi-v4

# begin: tuned CliffWalking-v1
# Tuned by scripts/toy_text.py tune (commit 27beb7a8 + uncommitted changes): 20 trials of sb3-ertsq sweep
# (TPE after 8 random, median pruner, trial seeds 0-19), 50,000 steps each; best: trial 0 (seed 0),
# mean greedy return -13 over 5 episodes. Evaluated on other seeds in docs/toy-text.md.
CliffWalking-v1:
  policy: TabularPolicy
  learning_rate: 0.17592396166258592
  gamma: 0.9
  exploration_rate: 0.09435740455933013
  planning_steps: 5
  buffer_size: 1000
  replacement: reward
  n_timesteps: 50000
  env_kwargs:
    max_episode_steps: 100
# end: tuned CliffWalking-v1
