# gymnasium's classic control at the step budgets where rl-zoo3's tuned SB3 DQN reaches its score (MountainCar-v0
# -100.8 at 120k steps, Acrobot-v1 -76.6 at 100k, CartPole-v1 500 at 50k): each algorithm with its tuned entry of
# sb3_ertsq/hyperparams/<algo>.yml (scripts/tune_classic_control.py: sweep trials on seeds 0-29) and with the library
# defaults, on 20 seeds no trial used (1000-1019), each scored by 10 greedy episodes on an env seeded apart.
#   sb3-ertsq experiment run experiments/classic-control.yml --out experiments/results/classic-control --workers 2
# SB3's DQN on the same seeds: experiments/classic-control-dqn.yml (300-500 steps/s: hours on two cores).
name: classic-control
description: >-
  The five algorithms on MountainCar-v0, Acrobot-v1 and CartPole-v1 at SB3 DQN's budgets, tuned (the YAML entries)
  and with the library defaults, on seeds 1000-1019; trial seeds 0-29 are refused.
seeds: {first: 1000, count: 20}
tuning_seeds: {first: 0, count: 30}
envs:
  MountainCar-v0: {steps: 120000, evaluation_episodes: 10}
  Acrobot-v1: {steps: 100000, evaluation_episodes: 10}
  # CartPole's velocities are unbounded: the grid spans the termination bounds and velocities of +-3 / +-3.5
  CartPole-v1:
    steps: 50000
    evaluation_episodes: 10
    settings: {bounds: [[-2.4, -3.0, -0.21, -3.5], [2.4, 3.0, 0.21, 3.5]]}
methods:
  qlearning: {algo: qlearning, label: tuned}
  erqlearning: {algo: erqlearning, label: tuned}
  dynaq: {algo: dynaq, label: tuned}
  treedynaq: {algo: treedynaq, label: tuned}
  ertsq: {algo: ertsq, label: tuned}
  qlearning-defaults: {algo: qlearning, hyperparams: defaults, label: library defaults}
  erqlearning-defaults: {algo: erqlearning, hyperparams: defaults, label: library defaults}
  dynaq-defaults: {algo: dynaq, hyperparams: defaults, label: library defaults}
  treedynaq-defaults: {algo: treedynaq, hyperparams: defaults, label: library defaults}
  ertsq-defaults: {algo: ertsq, hyperparams: defaults, label: library defaults}
reference: ertsq
final_episodes: 20
