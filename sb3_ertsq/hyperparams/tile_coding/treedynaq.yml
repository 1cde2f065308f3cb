# Tile-coded entries (policy_kwargs representation: tile_coding) for gymnasium's classic control, tuned by
# scripts/tune_classic_control.py --representation tile_coding; read by specs with hyperparams: yaml/tile_coding.
# begin: tuned Acrobot-v1
# Tuned by scripts/tune_classic_control.py (commit 973685b): 30 trials of sb3-ertsq sweep
# (TPE after 10 random, median pruner, trial seeds 0-29), 100,000 steps each;
# best: trial 23 (seed 23), mean greedy return -119.8 over 5 episodes. Evaluated on other seeds in docs/classic-control.md.
Acrobot-v1:
  policy: TabularPolicy
  bins: 4
  policy_kwargs:
    representation: tile_coding
    representation_kwargs:
      tilings: 16
      tiles: 3
  learning_rate: 0.11512462385868262
  gamma: 0.995
  exploration_rate: 0.048609257008322644
  planning_steps: 1
  sample_threshold: 10
  state_variance_threshold: 4.080347552992996e-05
  reward_variance_threshold: 0.02980834425596799
  terminal_variance_threshold: null
  initial_q_value: 10.0
  n_timesteps: 100000
# end: tuned Acrobot-v1

# begin: tuned MountainCar-v0
# Tuned by scripts/tune_classic_control.py (commit 973685b): 30 trials of sb3-ertsq sweep
# (TPE after 10 random, median pruner, trial seeds 0-29), 120,000 steps each;
# best: trial 15 (seed 15), mean greedy return -101.6 over 5 episodes. Evaluated on other seeds in docs/classic-control.md.
MountainCar-v0:
  policy: TabularPolicy
  bins: 10
  policy_kwargs:
    representation: tile_coding
    representation_kwargs:
      tilings: 8
      tiles: 8
  learning_rate: 0.08420559414157462
  gamma: 0.995
  exploration_rate: 0.039153786805494625
  planning_steps: 2
  sample_threshold: 15
  state_variance_threshold: 1.0895038701516341e-06
  reward_variance_threshold: 11.705970446771595
  terminal_variance_threshold: null
  initial_q_value: 0.0
  n_timesteps: 120000
# end: tuned MountainCar-v0

# begin: tuned CartPole-v1
# Tuned by scripts/tune_classic_control.py (commit 973685b): 30 trials of sb3-ertsq sweep
# (TPE after 10 random, median pruner, trial seeds 0-29), 50,000 steps each;
# best: trial 14 (seed 14), mean greedy return 500.0 over 5 episodes. Evaluated on other seeds in docs/classic-control.md.
CartPole-v1:
  policy: TabularPolicy
  bounds: [[-2.4, -3.0, -0.21, -3.5], [2.4, 3.0, 0.21, 3.5]]
  bins: 6
  policy_kwargs:
    representation: tile_coding
    representation_kwargs:
      tilings: 4
      tiles: 8
  learning_rate: 0.4280501621575957
  gamma: 0.995
  exploration_rate: 0.2930952690490131
  planning_steps: 15
  sample_threshold: 5
  state_variance_threshold: 1.0608872966924025e-05
  reward_variance_threshold: 0.15692805927731363
  terminal_variance_threshold: null
  initial_q_value: 20.0
  n_timesteps: 50000
# end: tuned CartPole-v1
