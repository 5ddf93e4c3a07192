#!/bin/bash
# (init_from: the first shipped model, git show c80b755:src/maif/checkpoints/mfceq.pt > runs/mfceq_v1.pt)
# issue 15 retrain, candidate v2g (2026-12-18 session 2, 11:25, core 1): v2d with exploration.guide 0.8 -> 0 (the fourth collapse test: epsilon's random actions uniform instead of 80 % along the shortest path, i.e. broader data)
# (a fine-tune of the first shipped model) same seed, levels and epsilon-0.1 behaviour policy as v2d (paired with it); only the
# named setting differs
cd "$(git rev-parse --show-toplevel)"
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c 1 maif train experiment=default env.num_envs=16 out_dir=runs/v2g \
  init_from=runs/mfceq_v1.pt seed=3 exploration.guide=0.0 progress=false \
  'curriculum.levels=[{map_size:32,num_agents:10},{map_size:32,num_agents:20},{map_size:48,num_agents:16},{map_size:32,num_agents:30}]' \
  curriculum.threshold=0.95 loss.homotopy_updates=1 exploration.eps_init=0.1 \
  env.preference_low=0.8 env.preference_widen_frames=300000 \
  eval.beta=50 eval.preference=0.8 collector.total_frames=8000000 checkpoint_every=10
