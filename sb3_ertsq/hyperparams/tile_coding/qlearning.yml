# Tile-coded entries (policy_kwargs representation: tile_coding) for gymnasium's classic control, tuned by
# scripts/tune_classic_control.py --representation tile_coding; read by specs with hyperparams: yaml/tile_coding.
# begin: tuned Acrobot-v1
# Tuned by scripts/tune_classic_control.py (commit 1e8ea90): 30 trials of sb3-ertsq sweep
# (TPE after 10 random, median pruner, trial seeds 0-29), 100,000 steps each;
# best: trial 18 (seed 18), mean greedy return -84.2 over 5 episodes. Evaluated on other seeds in docs/classic-control.md.
Acrobot-v1:
  policy: TabularPolicy
  bins: 4
  policy_kwargs:
    representation: tile_coding
    representation_kwargs:
      tilings: 16
      tiles: 5
  learning_rate: 0.6085438271946004
  gamma: 1.0
  exploration_rate: 0.02352798386627498
  initial_q_value: 0.0
  trace_decay: 0.8
  n_timesteps: 100000
# end: tuned Acrobot-v1

# begin: tuned MountainCar-v0
# Tuned by scripts/tune_classic_control.py (commit 973685b): 30 trials of sb3-ertsq sweep
# (TPE after 10 random, median pruner, trial seeds 0-29), 120,000 steps each;
# best: trial 14 (seed 14), mean greedy return -98.8 over 5 episodes. Evaluated on other seeds in docs/classic-control.md.
MountainCar-v0:
  policy: TabularPolicy
  bins: 10
  policy_kwargs:
    representation: tile_coding
    representation_kwargs:
      tilings: 16
      tiles: 10
  learning_rate: 0.5480820474366875
  gamma: 0.995
  exploration_rate: 0.02264560318183772
  initial_q_value: 0.0
  n_timesteps: 120000
# end: tuned MountainCar-v0

# begin: tuned CartPole-v1
# Tuned by scripts/tune_classic_control.py (commit 973685b): 30 trials of sb3-ertsq sweep
# (TPE after 10 random, median pruner, trial seeds 0-29), 50,000 steps each;
# best: trial 11 (seed 11), mean greedy return 500.0 over 5 episodes. Evaluated on other seeds in docs/classic-control.md.
CartPole-v1:
  policy: TabularPolicy
  bounds: [[-2.4, -3.0, -0.21, -3.5], [2.4, 3.0, 0.21, 3.5]]
  bins: 6
  policy_kwargs:
    representation: tile_coding
    representation_kwargs:
      tilings: 8
      tiles: 3
  learning_rate: 0.15996269022021462
  gamma: 0.99
  exploration_rate: 0.2625114310675271
  initial_q_value: 100.0
  n_timesteps: 50000
# end: tuned CartPole-v1
