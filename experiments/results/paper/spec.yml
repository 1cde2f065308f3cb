# The paper's protocol (section 4): the six methods of Figs. 9 and 12 and ERTS-Q's split rules (Tables II and IV),
# plus PrioritizedERTSQ (the paper's future work, section 5), 40 rounds each, on both of the paper's envs.
#   sb3-ertsq experiment run experiments/paper.yml --out experiments/results/paper --workers 2
#   sb3-ertsq experiment report experiments/results/paper
# The settings are the envs' entries of sb3_ertsq/hyperparams/<algo>.yml (Tables I and III).
name: paper
description: >-
  The paper's protocol: 40 rounds of 200 mountain-car episodes (at most 2000 steps) and of 500 maze episodes (at most
  5000 steps); the paper's metric is the first episode at which the 40-round mean episode length is at most 600 / 1000.
# Seeds 120-159: the reading of eq. 13 that ERTS-Q uses by default was chosen on seeds 0-39 (docs/study.md) and
# confirmed on 80-119, so the comparison of the methods runs on seeds no choice used.
seeds: {first: 120, count: 40}
tuning_seeds: {first: 0, count: 40}
envs:
  MountainCarEnv-v0: {episodes: 200, max_episode_steps: 2000, threshold: 600}
  MazeEnv-v0: {episodes: 500, max_episode_steps: 5000, threshold: 1000}
methods:
  qlearning: {algo: qlearning, label: Q-learning}
  erqlearning-time: {algo: erqlearning, overrides: {replacement: time}, label: Q-learning + ER by time}
  erqlearning-reward: {algo: erqlearning, overrides: {replacement: reward}, label: Q-learning + ER by reward}
  dynaq: {algo: dynaq, label: Dyna-Q}
  treedynaq: {algo: treedynaq, label: tree-based Dyna-Q}
  ertsq: {algo: ertsq, overrides: {split_rule: aom}, label: ERTS-Q (AOM split rule)}
  ertsq-mor: {algo: ertsq, overrides: {split_rule: mor}, label: ERTS-Q with the MOR split rule}
  ertsq-uss: {algo: ertsq, overrides: {split_rule: uss}, label: ERTS-Q with the USS split rule}
  prioritizedertsq: {algo: prioritizedertsq, label: prioritized sweeping on the tree}
reference: ertsq
final_episodes: 20
