#!/bin/bash
# (init_from: the first shipped model, git show c80b755:src/maif/checkpoints/mfceq.pt > runs/mfceq_v1.pt)
# issue 15 retrain, candidate v2d (2026-12-18, 08:14, core 1): a fresh fine-tune of the shipped
# model with the ablation's best single lever, exactly its row's recipe (the control's epsilon 0.1
# behaviour policy + the preference curriculum: lam ~ U[low, 1), low 0.8 -> 0 over 300 k frames)
cd "$(git rev-parse --show-toplevel)"
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c 1 maif train experiment=default env.num_envs=16 out_dir=runs/v2d \
  init_from=runs/mfceq_v1.pt seed=3 progress=false \
  'curriculum.levels=[{map_size:32,num_agents:10},{map_size:32,num_agents:20},{map_size:48,num_agents:16},{map_size:32,num_agents:30}]' \
  curriculum.threshold=0.95 loss.homotopy_updates=1 exploration.eps_init=0.1 \
  env.preference_low=0.8 env.preference_widen_frames=300000 \
  eval.beta=50 eval.preference=0.8 collector.total_frames=8000000 checkpoint_every=10
