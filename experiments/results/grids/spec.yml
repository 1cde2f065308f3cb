# Grid sensitivity: every method of experiments/paper.yml on three grids of discrete(·): half the paper's, the
# paper's and double (mountain car 20x20, 40x40, 80x80; maze 30x30, 60x60, 120x120), the paper's settings otherwise.
# The tree methods' σ²_sth is the paper's converted to fractions of the range (state_variance_units: range), so
# their trees are the same on every grid and only the Q-table's resolution changes: σ²_sth (cells) / bins² of the
# paper's grid. The -paper rows are experiments/paper.yml's settings with σ²_sth in ranges (the same trees).
#   sb3-ertsq experiment run experiments/grids.yml --out experiments/results/grids --workers 2
name: grids
description: >-
  Every method on half, the paper's and double the paper's grid of discrete(·) (the tree methods' trees unchanged),
  under the paper's protocol on seeds 120-159.
# Seeds 120-159, as experiments/paper.yml: ERTS-Q's default reading of eq. 13 was chosen on seeds 0-39.
seeds: {first: 120, count: 40}
tuning_seeds: {first: 0, count: 40}
envs:
  MountainCarEnv-v0: {episodes: 200, max_episode_steps: 2000, threshold: 600}
  MazeEnv-v0: {episodes: 500, max_episode_steps: 5000, threshold: 1000}
methods:
  qlearning-half:
    {algo: qlearning, env_overrides: {MountainCarEnv-v0: {bins: [20, 20]}, MazeEnv-v0: {bins: [30, 30]}}}
  qlearning-paper:
    {algo: qlearning, env_overrides: {MountainCarEnv-v0: {bins: [40, 40]}, MazeEnv-v0: {bins: [60, 60]}}}
  qlearning-double:
    {algo: qlearning, env_overrides: {MountainCarEnv-v0: {bins: [80, 80]}, MazeEnv-v0: {bins: [120, 120]}}}
  erqlearning-time-half:
    {algo: erqlearning, overrides: {replacement: time}, env_overrides: {MountainCarEnv-v0: {bins: [20, 20]}, MazeEnv-v0: {bins: [30, 30]}}}
  erqlearning-time-paper:
    {algo: erqlearning, overrides: {replacement: time}, env_overrides: {MountainCarEnv-v0: {bins: [40, 40]}, MazeEnv-v0: {bins: [60, 60]}}}
  erqlearning-time-double:
    {algo: erqlearning, overrides: {replacement: time}, env_overrides: {MountainCarEnv-v0: {bins: [80, 80]}, MazeEnv-v0: {bins: [120, 120]}}}
  erqlearning-reward-half:
    {algo: erqlearning, overrides: {replacement: reward}, env_overrides: {MountainCarEnv-v0: {bins: [20, 20]}, MazeEnv-v0: {bins: [30, 30]}}}
  erqlearning-reward-paper:
    {algo: erqlearning, overrides: {replacement: reward}, env_overrides: {MountainCarEnv-v0: {bins: [40, 40]}, MazeEnv-v0: {bins: [60, 60]}}}
  erqlearning-reward-double:
    {algo: erqlearning, overrides: {replacement: reward}, env_overrides: {MountainCarEnv-v0: {bins: [80, 80]}, MazeEnv-v0: {bins: [120, 120]}}}
  dynaq-half:
    {algo: dynaq, env_overrides: {MountainCarEnv-v0: {bins: [20, 20]}, MazeEnv-v0: {bins: [30, 30]}}}
  dynaq-paper:
    {algo: dynaq, env_overrides: {MountainCarEnv-v0: {bins: [40, 40]}, MazeEnv-v0: {bins: [60, 60]}}}
  dynaq-double:
    {algo: dynaq, env_overrides: {MountainCarEnv-v0: {bins: [80, 80]}, MazeEnv-v0: {bins: [120, 120]}}}
  treedynaq-half:
    {algo: treedynaq, env_overrides: {MountainCarEnv-v0: {bins: [20, 20], state_variance_threshold: 2.0257165625e-05, state_variance_units: range}, MazeEnv-v0: {bins: [30, 30], state_variance_threshold: 8.333333333333333e-05, state_variance_units: range}}}
  treedynaq-paper:
    {algo: treedynaq, env_overrides: {MountainCarEnv-v0: {bins: [40, 40], state_variance_threshold: 2.0257165625e-05, state_variance_units: range}, MazeEnv-v0: {bins: [60, 60], state_variance_threshold: 8.333333333333333e-05, state_variance_units: range}}}
  treedynaq-double:
    {algo: treedynaq, env_overrides: {MountainCarEnv-v0: {bins: [80, 80], state_variance_threshold: 2.0257165625e-05, state_variance_units: range}, MazeEnv-v0: {bins: [120, 120], state_variance_threshold: 8.333333333333333e-05, state_variance_units: range}}}
  ertsq-half:
    {algo: ertsq, overrides: {split_rule: aom}, env_overrides: {MountainCarEnv-v0: {bins: [20, 20], state_variance_threshold: 2.0257165625e-05, state_variance_units: range}, MazeEnv-v0: {bins: [30, 30], state_variance_threshold: 8.333333333333333e-05, state_variance_units: range}}}
  ertsq-paper:
    {algo: ertsq, overrides: {split_rule: aom}, env_overrides: {MountainCarEnv-v0: {bins: [40, 40], state_variance_threshold: 2.0257165625e-05, state_variance_units: range}, MazeEnv-v0: {bins: [60, 60], state_variance_threshold: 8.333333333333333e-05, state_variance_units: range}}}
  ertsq-double:
    {algo: ertsq, overrides: {split_rule: aom}, env_overrides: {MountainCarEnv-v0: {bins: [80, 80], state_variance_threshold: 2.0257165625e-05, state_variance_units: range}, MazeEnv-v0: {bins: [120, 120], state_variance_threshold: 8.333333333333333e-05, state_variance_units: range}}}
  prioritizedertsq-half:
    {algo: prioritizedertsq, env_overrides: {MountainCarEnv-v0: {bins: [20, 20], state_variance_threshold: 2.0257165625e-05, state_variance_units: range}, MazeEnv-v0: {bins: [30, 30], state_variance_threshold: 8.333333333333333e-05, state_variance_units: range}}}
  prioritizedertsq-paper:
    {algo: prioritizedertsq, env_overrides: {MountainCarEnv-v0: {bins: [40, 40], state_variance_threshold: 2.0257165625e-05, state_variance_units: range}, MazeEnv-v0: {bins: [60, 60], state_variance_threshold: 8.333333333333333e-05, state_variance_units: range}}}
  prioritizedertsq-double:
    {algo: prioritizedertsq, env_overrides: {MountainCarEnv-v0: {bins: [80, 80], state_variance_threshold: 2.0257165625e-05, state_variance_units: range}, MazeEnv-v0: {bins: [120, 120], state_variance_threshold: 8.333333333333333e-05, state_variance_units: range}}}
reference: ertsq-paper
final_episodes: 20
