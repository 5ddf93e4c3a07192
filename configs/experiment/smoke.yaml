# @package _global_
# A tiny end-to-end run: finishes in well under a minute on 2 CPU cores.
experiment: smoke
out_dir: runs/smoke
checkpoint_every: 4
env:
  formation_size: 3
  num_envs: 4
  max_steps: 32
curriculum:
  levels:
    - {map_size: 12, num_agents: 3}
    - {map_size: 14, num_agents: 4}
  threshold: 0.5
  window: 8
model:
  obs_channels: [8, 8]
  obs_features: 32
  rel_radius: 3
  rel_channels: [8, 8]
  rel_features: 16
  state_features: 32
  hidden: 32
loss:
  num_preferences: 2
  homotopy_updates: 64
  target_tau: 0.05
exploration:
  annealing_frames: 512
collector:
  frames_per_batch: 64
  total_frames: 1024
  init_random_frames: 64
buffer:
  size: 2048
  batch_size: 16
optim:
  lr: 1e-3
  updates_per_batch: 2
eval:
  every: 8
  num_episodes: 4
