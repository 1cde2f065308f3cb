# Plain tabular Q-learning (eq. 3).
# The paper's settings per env, rl-zoo3 style: keys are constructor kwargs, plus n_timesteps.
# MountainCarEnv-v0: Table I; MazeEnv-v0: Table III. bins: the Q grid of discrete(.) (docs/paper-notes.md).

MountainCarEnv-v0:
  n_timesteps: 300000
  learning_rate: 0.7
  gamma: 0.8
  exploration_rate: 0.05
  bins: [40, 40]

MazeEnv-v0:
  n_timesteps: 2000000
  learning_rate: 0.9
  gamma: 0.85
  exploration_rate: 0.3
  bins: [60, 60]
