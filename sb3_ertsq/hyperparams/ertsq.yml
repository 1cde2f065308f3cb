# ERTS-Q (Algorithms 2-4).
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

# begin: tuned Acrobot-v1
# Tuned by scripts/tune_classic_control.py (commit 237f78a + uncommitted changes): 30 trials of sb3-ertsq sweep
# (TPE after 10 random, median pruner, trial seeds 0-29), 100,000 steps each;
# best: trial 24 (seed 24), mean greedy return -307.0 over 5 episodes. Evaluated on other seeds in docs/classic-control.md.
Acrobot-v1:
  policy: TabularPolicy
  learning_rate: 0.058843114595702656
  gamma: 0.85
  exploration_rate: 0.029479435008819194
  planning_steps: 5
  sample_threshold: 10
  state_variance_threshold: 0.00022165829963107295
  reward_variance_threshold: 0.050833182327592874
  terminal_variance_threshold: null
  exploration_weight: 0.7496716897203425
  delta_q_scale: absolute
  delta_q: latest  # the default when this entry was tuned
  bins: 10
  n_timesteps: 100000
# end: tuned Acrobot-v1

# begin: tuned MountainCar-v0
# Tuned by scripts/tune_classic_control.py (commit 237f78a + uncommitted changes): 30 trials of sb3-ertsq sweep
# (TPE after 10 random, median pruner, trial seeds 0-29), 120,000 steps each;
# best: trial 25 (seed 25), mean greedy return -144.6 over 5 episodes. Evaluated on other seeds in docs/classic-control.md.
MountainCar-v0:
  policy: TabularPolicy
  learning_rate: 0.12371024285881485
  gamma: 0.95
  exploration_rate: 0.025841334528959547
  planning_steps: 15
  sample_threshold: 10
  state_variance_threshold: 1.7792177980592811e-06
  reward_variance_threshold: 0.006177481110522868
  terminal_variance_threshold: null
  exploration_weight: 0.8020126470990623
  delta_q_scale: absolute
  delta_q: latest  # the default when this entry was tuned
  bins: 30
  n_timesteps: 120000
# end: tuned MountainCar-v0

# begin: tuned CartPole-v1
# Tuned by scripts/tune_classic_control.py (commit 237f78a + uncommitted changes): 30 trials of sb3-ertsq sweep
# (TPE after 10 random, median pruner, trial seeds 0-29), 50,000 steps each;
# best: trial 14 (seed 14), mean greedy return 358.0 over 5 episodes. Evaluated on other seeds in docs/classic-control.md.
CartPole-v1:
  policy: TabularPolicy
  bounds: [[-2.4, -3.0, -0.21, -3.5], [2.4, 3.0, 0.21, 3.5]]
  learning_rate: 0.4410766196424855
  gamma: 0.85
  exploration_rate: 0.14836842004482848
  planning_steps: 15
  sample_threshold: 15
  state_variance_threshold: 2.5934102301900213e-06
  reward_variance_threshold: 0.08459661463260355
  terminal_variance_threshold: 0.01
  exploration_weight: 0.037332112129197514
  delta_q_scale: relative
  delta_q: latest  # the default when this entry was tuned
  bins: 14
  n_timesteps: 50000
# end: tuned CartPole-v1
