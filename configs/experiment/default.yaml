# @package _global_
# A CPU-sized run (2 cores, a few hours) meant to reach the 32x32 / 10-agent level.
experiment: default
out_dir: runs/default
checkpoint_every: 20
env:
  formation_size: 9
  num_envs: 16
curriculum:
  levels:
    - {map_size: 30, num_agents: 5}
    - {map_size: 32, num_agents: 5}
    - {map_size: 32, num_agents: 8}
    - {map_size: 32, num_agents: 10}
    - {map_size: 40, num_agents: 10}
  threshold: 0.9
  window: 100
collector:
  frames_per_batch: 512
  total_frames: 2000000
  init_random_frames: 2048
buffer:
  size: 50000
  batch_size: 64
optim:
  updates_per_batch: 8
eval:
  every: 20
  num_episodes: 16
