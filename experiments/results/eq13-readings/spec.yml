# Does eq. 13 matter? ERTS-Q under each reading of eq. 13 (one changed at a time from the paper's settings,
# sb3_ertsq/hyperparams/ertsq.yml, with the reading that was the default then: ΔQ latest) against tree-based Dyna-Q, which learns the same tree and plans with uniformly
# random actions: the only difference from ERTS-Q is eq. 13. The paper's protocol, seeds 0-39.
# These seeds choose a reading; experiments/eq13-confirm.yml tests the choice on seeds 80-119, which no choice used.
#   sb3-ertsq experiment run experiments/eq13-readings.yml --out experiments/results/eq13-readings --workers 2
name: eq13-readings
description: >-
  ERTS-Q with one reading of eq. 13 changed at a time, against TreeDynaQ (the same tree, random planning actions),
  under the paper's protocol on seeds 0-39 (the seeds a reading is chosen on).
seeds: {first: 0, count: 40}
envs:
  MountainCarEnv-v0: {episodes: 200, max_episode_steps: 2000, threshold: 600}
  MazeEnv-v0: {episodes: 500, max_episode_steps: 5000, threshold: 1000}
methods:
  treedynaq: {algo: treedynaq, label: "the same tree, uniformly random planning actions (no eq. 13)"}
  ertsq-latest:
    {algo: ertsq, overrides: {delta_q: latest}, label: "the default reading until this study: ΔQ = |δ| of the pair's latest update; C per leaf; log C; |ΔQ| absolute"}
  ertsq-accumulated: {algo: ertsq, overrides: {delta_q: accumulated}, label: "ΔQ: |δ| of real updates since last planned"}
  ertsq-predicted: {algo: ertsq, overrides: {delta_q: predicted}, label: "ΔQ: |δ| the tree's prediction would give now"}
  ertsq-cell-counts: {algo: ertsq, overrides: {delta_q: latest, planning_counts: cell}, label: "C per cell of discrete(·)"}
  ertsq-log1p: {algo: ertsq, overrides: {delta_q: latest, exploration_log: log1p}, label: "log(1 + C)"}
  ertsq-relative: {algo: ertsq, overrides: {delta_q: latest, delta_q_scale: relative}, label: "|ΔQ(s, a)| / max_b |ΔQ(s, b)|"}
  ertsq-lambda-0: {algo: ertsq, overrides: {delta_q: latest, exploration_weight: 0.0}, label: "λ = 0"}
  ertsq-lambda-0.1: {algo: ertsq, overrides: {delta_q: latest, exploration_weight: 0.1}, label: "λ = 0.1"}
  ertsq-lambda-0.3: {algo: ertsq, overrides: {delta_q: latest, exploration_weight: 0.3}, label: "λ = 0.3 (the mountain car's default)"}
  ertsq-lambda-0.45: {algo: ertsq, overrides: {delta_q: latest, exploration_weight: 0.45}, label: "λ = 0.45"}
  ertsq-lambda-0.9: {algo: ertsq, overrides: {delta_q: latest, exploration_weight: 0.9}, label: "λ = 0.9 (the maze's default)"}
  ertsq-nu-0: {algo: ertsq, overrides: {delta_q: latest, unvisited_count: 0.0}, label: "ν = 0"}
  ertsq-nu-0.75: {algo: ertsq, overrides: {delta_q: latest, unvisited_count: 0.75}, label: "ν = 0.75"}
  ertsq-nu-0.99: {algo: ertsq, overrides: {delta_q: latest, unvisited_count: 0.99}, label: "ν = 0.99"}
reference: treedynaq
final_episodes: 20
