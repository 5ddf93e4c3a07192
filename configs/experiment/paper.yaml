# @package _global_
# The paper's settings (batch 192, curriculum from 30x30 / 5 agents up to 64x64 / 30 agents);
# meant for a GPU learner with several collector processes.
experiment: paper
out_dir: runs/paper
device: cuda
checkpoint_every: 50
env:
  formation_size: 9
  num_envs: 64
curriculum:
  levels:
    - {map_size: 30, num_agents: 5}
    - {map_size: 32, num_agents: 10}
    - {map_size: 40, num_agents: 10}
    - {map_size: 48, num_agents: 16}
    - {map_size: 48, num_agents: 20}
    - {map_size: 64, num_agents: 20}
    - {map_size: 64, num_agents: 30}
  threshold: 0.9
  window: 200
model:
  obs_channels: [32, 64]
  obs_features: 256
  rel_channels: [32, 64]
  rel_features: 128
  state_features: 256
  hidden: 256
collector:
  frames_per_batch: 4096
  total_frames: 100000000
  num_collectors: 4
  init_random_frames: 16384
buffer:
  size: 500000
  batch_size: 192
optim:
  updates_per_batch: 32
eval:
  every: 50
  num_episodes: 64
