# @package _global_
# The CPU run that trained the shipped model (src/maif/checkpoints/mfceq.pt; issue 6): one core,
# ~100 minutes. Changes from the paper / TrainConfig defaults, and why (benchmarks/README.md):
# - epsilon-greedy exploration with guide=0.8 instead of Boltzmann: 80 % of the random actions
#   follow the shortest-path channels in one fixed order, so exploring teams reach their goals
#   in formation from the first episode (Boltzmann on near-equal Q-values is a random walk that
#   never reaches a goal 40+ cells away on 2 cores' budget);
# - env.shaping=1.0: a progress bonus on the path objective (ProgressBonus), which turns
#   the sparse "on the goal" signal into a dense one; with 0.2 the greedy team stays in the
#   "everyone waits" equilibrium (a lone mover breaks the formation; see benchmarks/README.md);
# - eps_end=0.1: some exploration to the end, so stalled teams keep producing moves.
# - a longer curriculum that ends at 48x48 / 16 agents (the Table I setting), judged on the
#   greedy evaluations (curriculum.judge=eval): guided exploration alone solves every level.
# - env.num_envs=64 (issue 14; the shipped models trained with 16): the policy's forward is
#   small-batch bound, so 64 envs per collector collect 1.8-2.5x (1 collector) / 2.1-2.6x (2)
#   the frames/s of 16 on these 2 cores (benchmarks/README.md, train_throughput.py); the leg
#   scripts under benchmarks/results/ pin env.num_envs=16 where they ran with it.
experiment: default
out_dir: runs/default
checkpoint_every: 20
env:
  formation_size: 9
  num_envs: 64
  shaping: 1.0
  shaping_kind: progress  # the undiscounted ProgressBonus that trained the shipped model
curriculum:
  levels:
    - {map_size: 30, num_agents: 5}
    - {map_size: 32, num_agents: 5}
    - {map_size: 32, num_agents: 8}
    - {map_size: 32, num_agents: 10}
    - {map_size: 40, num_agents: 10}
    - {map_size: 32, num_agents: 16}
    - {map_size: 48, num_agents: 16}
  threshold: 0.9
  window: 100
  judge: eval
exploration:
  kind: epsilon
  eps_init: 1.0
  eps_end: 0.1
  guide: 0.8
  annealing_frames: 300000
collector:
  frames_per_batch: 512
  total_frames: 19999744
  init_random_frames: 2048
buffer:
  size: 50000
  batch_size: 64
optim:
  updates_per_batch: 8
eval:
  every: 20
  num_episodes: 16
