# Plain tabular Q-learning (eq. 3).
# The paper's settings per env in rl-zoo3's format (docs/zoo.md): policy, n_timesteps, and constructor kwargs.
# MountainCarEnv-v0: Table I; MazeEnv-v0: Table III. bins: the Q grid of discrete(.) (docs/paper-notes.md).

MountainCarEnv-v0:
  policy: TabularPolicy
  n_timesteps: 300000
  learning_rate: 0.7
  gamma: 0.8
  exploration_rate: 0.05
  bins: [40, 40]

MazeEnv-v0:
  policy: TabularPolicy
  n_timesteps: 2000000
  learning_rate: 0.9
  gamma: 0.85
  exploration_rate: 0.3
  bins: [60, 60]

# begin: tuned Acrobot-v1
# Tuned by scripts/tune_classic_control.py (commit 237f78a + uncommitted changes): 30 trials of sb3-ertsq sweep
# (TPE after 10 random, median pruner, trial seeds 0-29), 100,000 steps each;
# best: trial 8 (seed 8), mean greedy return -227.8 over 5 episodes. Evaluated on other seeds in docs/classic-control.md.
Acrobot-v1:
  policy: TabularPolicy
  learning_rate: 0.0899517634094012
  gamma: 0.99
  exploration_rate: 0.20068010892789756
  bins: 4
  n_timesteps: 100000
# end: tuned Acrobot-v1

# begin: tuned MountainCar-v0
# Tuned by scripts/tune_classic_control.py (commit 237f78a + uncommitted changes): 30 trials of sb3-ertsq sweep
# (TPE after 10 random, median pruner, trial seeds 0-29), 120,000 steps each;
# best: trial 8 (seed 8), mean greedy return -154.2 over 5 episodes. Evaluated on other seeds in docs/classic-control.md.
MountainCar-v0:
  policy: TabularPolicy
  learning_rate: 0.0899517634094012
  gamma: 0.99
  exploration_rate: 0.20068010892789756
  bins: 10
  n_timesteps: 120000
# end: tuned MountainCar-v0

# begin: tuned CartPole-v1
# Tuned by scripts/tune_classic_control.py (commit 237f78a + uncommitted changes): 30 trials of sb3-ertsq sweep
# (TPE after 10 random, median pruner, trial seeds 0-29), 50,000 steps each;
# best: trial 8 (seed 8), mean greedy return 369.2 over 5 episodes. Evaluated on other seeds in docs/classic-control.md.
CartPole-v1:
  policy: TabularPolicy
  bounds: [[-2.4, -3.0, -0.21, -3.5], [2.4, 3.0, 0.21, 3.5]]
  learning_rate: 0.4470353586057446
  gamma: 0.99
  exploration_rate: 0.20988545032123873
  bins: 14
  n_timesteps: 50000
# end: tuned CartPole-v1

# begin: tuned Blackjack-v1
# Tuned by scripts/toy_text.py tune (commit 27beb7a8 + uncommitted changes): 20 trials of sb3-ertsq sweep
# (TPE after 8 random, median pruner, trial seeds 0-19), 200,000 steps each; best: trial 9 (seed 9),
# mean greedy return -0.0414 over 10000 episodes. Evaluated on other seeds in docs/toy-text.md.
Blackjack-v1:
  policy: TabularPolicy
  learning_rate: 0.05177955824861109
  gamma: 0.995
  exploration_rate: 0.15224143125184977
  n_timesteps: 200000
# end: tuned Blackjack-v1

# begin: tuned FrozenLake8x8-v1
# Tuned by scripts/toy_text.py tune (commit 27beb7a8 + uncommitted changes): 20 trials of sb3-ertsq sweep
# (TPE after 8 random, median pruner, trial seeds 0-19), 300,000 steps each; best: trial 13 (seed 13),
# mean greedy return 0.898 over 500 episodes. Evaluated on other seeds in docs/toy-text.md.
FrozenLake8x8-v1:
  policy: TabularPolicy
  learning_rate: 0.1814267641069085
  gamma: 0.995
  exploration_rate: 0.1681098023367452
  n_timesteps: 300000
# end: tuned FrozenLake8x8-v1

# begin: tuned FrozenLake-v1
# Tuned by scripts/toy_text.py tune (commit 27beb7a8 + uncommitted changes): 20 trials of sb3-ertsq sweep
# (TPE after 8 random, median pruner, trial seeds 0-19), 100,000 steps each; best: trial 14 (seed 14),
# mean greedy return 0.745 over 1000 episodes. Evaluated on other seeds in docs/toy-text.md.
FrozenLake-v1:
  policy: TabularPolicy
  learning_rate: 0.08703293127200777
  gamma: 0.995
  exploration_rate: 0.1382839030744343
  n_timesteps: 100000
# end: tuned FrozenLake-v1

# begin: tuned Taxi-v4
# Tuned by scripts/toy_text.py tune (commit 27beb7a8 + uncommitted changes): 20 trials of sb3-ertsq sweep
# (TPE after 8 random, median pruner, trial seeds 0-19), 100,000 steps each; best: trial 7 (seed 7),
# mean greedy return 8.7 over 20 episodes. Evaluated on other seeds in docs/toy-text.md.
Taxi-v4:
  policy: TabularPolicy
  learning_rate: 0.921548991895576
  gamma: 0.85
  exploration_rate: 0.05321053152169062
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
  n_timesteps: 50000
  env_kwargs:
    max_episode_steps: 100
# end: tuned CliffWalking-v1
