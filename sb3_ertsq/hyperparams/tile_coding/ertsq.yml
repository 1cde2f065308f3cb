# Tile-coded entries (policy_kwargs representation: tile_coding) for gymnasium's classic control, tuned by
# scripts/tune_classic_control.py --representation tile_coding; read by specs with hyperparams: yaml/tile_coding.
# begin: tuned Acrobot-v1
# Tuned by scripts/tune_classic_control.py (commit 973685b): 30 trials of sb3-ertsq sweep
# (TPE after 10 random, median pruner, trial seeds 0-29), 100,000 steps each;
# best: trial 27 (seed 27), mean greedy return -128.0 over 5 episodes. Evaluated on other seeds in docs/classic-control.md.
Acrobot-v1:
  policy: TabularPolicy
  bins: 4
  policy_kwargs:
    representation: tile_coding
    representation_kwargs:
      tilings: 16
      tiles: 4
  learning_rate: 0.08616174429384874
  gamma: 0.95
  exploration_rate: 0.03818176461168247
  planning_steps: 1
  sample_threshold: 20
  state_variance_threshold: 2.9142382559800648e-05
  reward_variance_threshold: 0.003832258592974795
  terminal_variance_threshold: 0.01
  exploration_weight: 0.0019968378483936067
  delta_q_scale: relative
  initial_q_value: 0.0
  n_timesteps: 100000
# end: tuned Acrobot-v1

# begin: tuned MountainCar-v0
# Tuned by scripts/tune_classic_control.py (commit 973685b): 31 trials of sb3-ertsq sweep
# (TPE after 10 random, median pruner, trial seeds 0-29), 120,000 steps each;
# best: trial 18 (seed 18), mean greedy return -101.8 over 5 episodes. Evaluated on other seeds in docs/classic-control.md.
MountainCar-v0:
  policy: TabularPolicy
  bins: 10
  policy_kwargs:
    representation: tile_coding
    representation_kwargs:
      tilings: 16
      tiles: 10
  learning_rate: 0.07457483343095783
  gamma: 0.99
  exploration_rate: 0.07796660239766552
  planning_steps: 2
  sample_threshold: 5
  state_variance_threshold: 8.407476443532758e-06
  reward_variance_threshold: 0.05427545206449491
  terminal_variance_threshold: 0.01
  exploration_weight: 0.3560397599198283
  delta_q_scale: absolute
  initial_q_value: 10.0
  n_timesteps: 120000
# end: tuned MountainCar-v0

# begin: tuned CartPole-v1
# Tuned by scripts/tune_classic_control.py (commit 973685b): 30 trials of sb3-ertsq sweep
# (TPE after 10 random, median pruner, trial seeds 0-29), 50,000 steps each;
# best: trial 1 (seed 1), mean greedy return 500.0 over 5 episodes. Evaluated on other seeds in docs/classic-control.md.
CartPole-v1:
  policy: TabularPolicy
  bounds: [[-2.4, -3.0, -0.21, -3.5], [2.4, 3.0, 0.21, 3.5]]
  bins: 6
  policy_kwargs:
    representation: tile_coding
    representation_kwargs:
      tilings: 8
      tiles: 3
  learning_rate: 0.9070794034150389
  gamma: 0.995
  exploration_rate: 0.0552520437849739
  planning_steps: 1
  sample_threshold: 15
  state_variance_threshold: 5.4913660515205676e-05
  reward_variance_threshold: 0.08197894467472921
  terminal_variance_threshold: null
  exploration_weight: 0.32311088312762476
  delta_q_scale: relative
  initial_q_value: 0.0
  n_timesteps: 50000
# end: tuned CartPole-v1
