# Dyna-Q on the discretized table (Algorithm 1).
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

MazeEnv-v0:
  policy: TabularPolicy
  n_timesteps: 1000000
  learning_rate: 0.9
  gamma: 0.85
  exploration_rate: 0.3
  bins: [60, 60]
  planning_steps: 15

# begin: tuned Acrobot-v1
# Tuned by scripts/tune_classic_control.py (commit 237f78a + uncommitted changes): 30 trials of sb3-ertsq sweep
# (TPE after 10 random, median pruner, trial seeds 0-29), 100,000 steps each;
# best: trial 11 (seed 11), mean greedy return -195.6 over 5 episodes. Evaluated on other seeds in docs/classic-control.md.
Acrobot-v1:
  policy: TabularPolicy
  learning_rate: 0.289721844285354
  gamma: 0.95
  exploration_rate: 0.03552801060171354
  planning_steps: 5
  bins: 4
  n_timesteps: 100000
# end: tuned Acrobot-v1

# begin: tuned MountainCar-v0
# Tuned by scripts/tune_classic_control.py (commit 237f78a + uncommitted changes): 30 trials of sb3-ertsq sweep
# (TPE after 10 random, median pruner, trial seeds 0-29), 120,000 steps each;
# best: trial 15 (seed 15), mean greedy return -162.2 over 5 episodes. Evaluated on other seeds in docs/classic-control.md.
MountainCar-v0:
  policy: TabularPolicy
  learning_rate: 0.08466959508344044
  gamma: 0.99
  exploration_rate: 0.28484922811530466
  planning_steps: 10
  bins: 40
  n_timesteps: 120000
# end: tuned MountainCar-v0

# begin: tuned CartPole-v1
# Tuned by scripts/tune_classic_control.py (commit 237f78a + uncommitted changes): 30 trials of sb3-ertsq sweep
# (TPE after 10 random, median pruner, trial seeds 0-29), 50,000 steps each;
# best: trial 27 (seed 27), mean greedy return 319.2 over 5 episodes. Evaluated on other seeds in docs/classic-control.md.
CartPole-v1:
  policy: TabularPolicy
  bounds: [[-2.4, -3.0, -0.21, -3.5], [2.4, 3.0, 0.21, 3.5]]
  learning_rate: 0.0942108826406508
  gamma: 0.995
  exploration_rate: 0.21267900422904223
  planning_steps: 1
  bins: 10
  n_timesteps: 50000
# end: tuned CartPole-v1

# begin: tuned Blackjack-v1
# Tuned by scripts/toy_text.py tune (commit 27beb7a8 + uncommitted changes): 20 trials of sb3-ertsq sweep
# (TPE after 8 random, median pruner, trial seeds 0-19), 200,000 steps each; best: trial 11 (seed 11),
# mean greedy return -0.0463 over 10000 episodes. Evaluated on other seeds in docs/toy-text.md.
Blackjack-v1:
  policy: TabularPolicy
  learning_rate: 0.08919347540733032
  gamma: 0.8
  exploration_rate: 0.14918274827936978
  planning_steps: 2
  transition_model: sample
  n_timesteps: 200000
# end: tuned Blackjack-v1

# begin: tuned FrozenLake8x8-v1
# Tuned by scripts/toy_text.py tune (commit 27beb7a8 + uncommitted changes): 20 trials of sb3-ertsq sweep
# (TPE after 8 random, median pruner, trial seeds 0-19), 300,000 steps each; best: trial 19 (seed 19),
# mean greedy return 0.864 over 500 episodes. Evaluated on other seeds in docs/toy-text.md.
FrozenLake8x8-v1:
  policy: TabularPolicy
  learning_rate: 0.0528513063615782
  gamma: 0.995
  exploration_rate: 0.04757502822265953
  planning_steps: 5
  transition_model: sample
  n_timesteps: 300000
# end: tuned FrozenLake8x8-v1

# begin: tuned FrozenLake-v1
# Tuned by scripts/toy_text.py tune -p transition_model=sample (commit 683df264): 20 trials of sb3-ertsq sweep
# (TPE after 8 random, median pruner, trial seeds 0-19), 100,000 steps each; best: trial 7 (seed 7),
# mean greedy return 0.763 over 1000 episodes. Evaluated on other seeds in docs/toy-text.md.
FrozenLake-v1:
  policy: TabularPolicy
  transition_model: sample
  learning_rate: 0.2725746454140504
  gamma: 0.995
  exploration_rate: 0.014582311370071233
  planning_steps: 5
  n_timesteps: 100000
# end: tuned FrozenLake-v1

# begin: tuned Taxi-v4
# Tuned by scripts/toy_text.py tune (commit 27beb7a8 + uncommitted changes): 20 trials of sb3-ertsq sweep
# (TPE after 8 random, median pruner, trial seeds 0-19), 100,000 steps each; best: trial 19 (seed 19),
# mean greedy return 9.85 over 20 episodes. Evaluated on other seeds in docs/toy-text.md.
Taxi-v4:
  policy: TabularPolicy
  learning_rate: 0.3254325199387125
  gamma: 0.85
  exploration_rate: 0.2140567163019805
  planning_steps: 2
  transition_model: last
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
  transition_model: last
  n_timesteps: 50000
  env_kwargs:
    max_episode_steps: 100
# end: tuned CliffWalking-v1
