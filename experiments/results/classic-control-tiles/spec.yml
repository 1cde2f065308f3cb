# Beyond the uniform grid on gymnasium's classic control, at the step budgets where rl-zoo3's tuned SB3 DQN reaches
# its score (MountainCar-v0 -100.8 at 120k steps, Acrobot-v1 -76.6 at 100k, CartPole-v1 500 at 50k): each algorithm
# that learns with tile coding, with its tuned tile-coded entry (sb3_ertsq/hyperparams/tile_coding/<algo>.yml:
# scripts/tune_classic_control.py --representation tile_coding, trial seeds 0-29); ERTS-Q on the tree's partition
# with ERTS-Q's tile-tuned settings (not tuned for the partition); the tile-coded entries with Watkins's Q(λ), λ = 0.8
# (trace_decay: chosen on trial seeds 0-2 with QLearning on Acrobot-v1, not tuned with the rest); and the grid's tuned
# entries of
# experiments/classic-control.yml, on the same 20 seeds no trial used (1000-1019), each scored by 10 greedy episodes
# on an env seeded apart.
#   sb3-ertsq experiment run experiments/classic-control-tiles.yml --out experiments/results/classic-control-tiles --workers 2
name: classic-control-tiles
description: >-
  Tile coding, the tree's partition and the grid on MountainCar-v0, Acrobot-v1 and CartPole-v1 at SB3 DQN's
  budgets, on seeds 1000-1019; trial seeds 0-29 are refused.
seeds: {first: 1000, count: 20}
tuning_seeds: {first: 0, count: 30}
envs:
  MountainCar-v0: {steps: 120000, evaluation_episodes: 10}
  Acrobot-v1: {steps: 100000, evaluation_episodes: 10}
  CartPole-v1:
    steps: 50000
    evaluation_episodes: 10
    settings: {bounds: [[-2.4, -3.0, -0.21, -3.5], [2.4, 3.0, 0.21, 3.5]]}
methods:
  ertsq-tiles: {algo: ertsq, hyperparams: yaml/tile_coding, label: tile coding (tuned)}
  treedynaq-tiles: {algo: treedynaq, hyperparams: yaml/tile_coding, label: tile coding (tuned)}
  erqlearning-tiles: {algo: erqlearning, hyperparams: yaml/tile_coding, label: tile coding (tuned)}
  qlearning-tiles: {algo: qlearning, hyperparams: yaml/tile_coding, label: tile coding (tuned)}
  ertsq-partition:
    algo: ertsq
    hyperparams: yaml/tile_coding
    overrides: {policy_kwargs: {representation: tree_partition}}
    label: the tree's partition (ERTS-Q's tile-tuned settings)
  ertsq-tiles-traces: {algo: ertsq, hyperparams: yaml/tile_coding, overrides: {trace_decay: 0.8}, label: tile coding + Q(0.8)}
  treedynaq-tiles-traces:
    {algo: treedynaq, hyperparams: yaml/tile_coding, overrides: {trace_decay: 0.8}, label: tile coding + Q(0.8)}
  erqlearning-tiles-traces:
    {algo: erqlearning, hyperparams: yaml/tile_coding, overrides: {trace_decay: 0.8}, label: tile coding + Q(0.8)}
  qlearning-tiles-traces:
    {algo: qlearning, hyperparams: yaml/tile_coding, overrides: {trace_decay: 0.8}, label: tile coding + Q(0.8)}
  ertsq-grid: {algo: ertsq, label: grid (tuned)}
  qlearning-grid: {algo: qlearning, label: grid (tuned)}
reference: ertsq-tiles
final_episodes: 20
