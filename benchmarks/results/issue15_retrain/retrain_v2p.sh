#!/bin/bash
# (init_from: the first shipped model, git show c80b755:src/maif/checkpoints/mfceq.pt > runs/mfceq_v1.pt)
# issue 15 retrain, candidate v2p (2026-12-18 session 2, 10:56, core 1): v2d with lam ~ U[0.5, 1) throughout (the third collapse test: is it the low-lam preferences?)
# (a fine-tune of the first shipped model) same seed, levels and epsilon-0.1 behaviour policy as v2d (paired with it); only the
# named setting differs
cd "$(git rev-parse --show-toplevel)"
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c 1 maif train experiment=default env.num_envs=16 out_dir=runs/v2p \
  init_from=runs/mfceq_v1.pt seed=3 progress=false \
  'curriculum.levels=[{map_size:32,num_agents:10},{map_size:32,num_agents:20},{map_size:48,num_agents:16},{map_size:32,num_agents:30}]' \
  curriculum.threshold=0.95 loss.homotopy_updates=1 exploration.eps_init=0.1 \
  env.preference_low=0.5 env.preference_widen_frames=0 \
  eval.beta=50 eval.preference=0.8 collector.total_frames=8000000 checkpoint_every=10
