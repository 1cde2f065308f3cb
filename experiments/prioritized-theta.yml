# Why PrioritizedERTSQ loses on the mountain car (docs/prioritized-sweeping.md): its θ and predecessors per cell,
# one changed at a time from the paper's settings (sb3_ertsq/hyperparams/prioritizedertsq.yml: θ = 1e-4, 8), beside
# ERTS-Q and TreeDynaQ, under the paper's protocol on seeds 0-39: the seeds a setting would be chosen on (none was:
# no setting beats ERTS-Q, docs/prioritized-sweeping.md).
#   sb3-ertsq experiment run experiments/prioritized-theta.yml --out experiments/results/prioritized-theta --workers 2
name: prioritized-theta
description: >-
  PrioritizedERTSQ with θ (priority_threshold) and predecessors_per_cell changed one at a time, beside ERTS-Q and
  TreeDynaQ, under the paper's protocol on seeds 0-39 (the seeds a setting is chosen on).
seeds: {first: 0, count: 40}
envs:
  MountainCarEnv-v0: {episodes: 200, max_episode_steps: 2000, threshold: 600}
  MazeEnv-v0: {episodes: 500, max_episode_steps: 5000, threshold: 1000}
methods:
  ertsq: {algo: ertsq}
  treedynaq: {algo: treedynaq}
  prioritizedertsq: {algo: prioritizedertsq, label: "θ = 1e-4, 8 predecessors per cell (the defaults)"}
  prioritizedertsq-theta-0.01: {algo: prioritizedertsq, overrides: {priority_threshold: 0.01}, label: "θ = 0.01"}
  prioritizedertsq-theta-0.1: {algo: prioritizedertsq, overrides: {priority_threshold: 0.1}, label: "θ = 0.1"}
  prioritizedertsq-theta-0.5: {algo: prioritizedertsq, overrides: {priority_threshold: 0.5}, label: "θ = 0.5"}
  prioritizedertsq-theta-2: {algo: prioritizedertsq, overrides: {priority_threshold: 2.0}, label: "θ = 2"}
  prioritizedertsq-theta-10: {algo: prioritizedertsq, overrides: {priority_threshold: 10.0}, label: "θ = 10"}
  prioritizedertsq-pred-2: {algo: prioritizedertsq, overrides: {predecessors_per_cell: 2}, label: "2 predecessors per cell"}
  prioritizedertsq-pred-32: {algo: prioritizedertsq, overrides: {predecessors_per_cell: 32}, label: "32 predecessors per cell"}
reference: ertsq
final_episodes: 20
