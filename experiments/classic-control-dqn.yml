# SB3's DQN with rl-zoo3's tuned settings (sb3_ertsq.experiment.baselines) beside tuned ERTS-Q, on the seeds and
# budgets of experiments/classic-control.yml. DQN learns at 300-500 steps/s on one core: the 20 seeds take about
# 4 hours on two cores; `--seeds 5` about one.
#   sb3-ertsq experiment run experiments/classic-control-dqn.yml --out experiments/results/classic-control-dqn --workers 2 --seeds 5
name: classic-control-dqn
description: >-
  SB3's DQN (rl-zoo3's settings, MlpPolicy [256, 256], torch on one thread) and tuned ERTS-Q, greedy return after
  SB3 DQN's budgets, on seeds 1000-1019.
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
  dqn: {algo: dqn, label: "SB3 DQN, rl-zoo3's settings"}
  ertsq: {algo: ertsq, label: tuned}
reference: dqn
final_episodes: 20
