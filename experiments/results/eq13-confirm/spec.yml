# The readings of eq. 13 that experiments/eq13-readings.yml found best on seeds 0-39 (ΔQ predicted by the tree now;
# ΔQ accumulated, the runner-up on the mountain car), against the reading that was the default (ΔQ latest) and TreeDynaQ, on seeds 80-119:
# seeds no choice used. Seeds 0-39 are listed as tuning seeds, so a report refuses them here.
#   sb3-ertsq experiment run experiments/eq13-confirm.yml --out experiments/results/eq13-confirm --workers 2
name: eq13-confirm
description: >-
  The readings of eq. 13 chosen on seeds 0-39 (experiments/eq13-readings.yml), against the default reading and
  TreeDynaQ, under the paper's protocol on seeds 80-119, which no choice used.
seeds: {first: 80, count: 40}
tuning_seeds: {first: 0, count: 40}
envs:
  MountainCarEnv-v0: {episodes: 200, max_episode_steps: 2000, threshold: 600}
  MazeEnv-v0: {episodes: 500, max_episode_steps: 5000, threshold: 1000}
methods:
  ertsq-predicted: {algo: ertsq, overrides: {delta_q: predicted}, label: "ΔQ: |δ| the tree's prediction would give now"}
  ertsq-accumulated: {algo: ertsq, overrides: {delta_q: accumulated}, label: "ΔQ: |δ| of real updates since last planned"}
  ertsq-latest: {algo: ertsq, overrides: {delta_q: latest}, label: "the default reading until this study (ΔQ = |δ| of the pair's latest update)"}
  treedynaq: {algo: treedynaq, label: "the same tree, uniformly random planning actions (no eq. 13)"}
reference: ertsq-predicted
final_episodes: 20
