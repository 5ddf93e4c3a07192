#!/bin/bash
# issue 15, leg v4d (2026-12-19, sixth session, core 1): v3y's last checkpoint (v3x 19:58 + mixed 32x32 / 10: the paper formation nearly back, larger teams lost) fine-tuned on ONE
# level that rehearses every team size and both layouts: 32x32 with 10, 20 and 30 agents
# (num_agents a list: one collector and one replay buffer per team size, batches in turn), paper +
# scattered in every batch, lam in [0.5, 1). Every earlier leg lost what its level did not
# rehearse (layout or team size) within ~600 k frames.
cd "$(git rev-parse --show-toplevel)"
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c ${CORE:-1} maif train experiment=default out_dir=runs/v4d \
  init_from=benchmarks/results/issue15_retrain/v3y_last.pt seed=43 progress=false env.num_envs=64 \
  'curriculum.levels=[{map_size:32,num_agents:[10,20,30],layout:[paper,scattered]}]' \
  loss.homotopy_updates=1 loss.homotopy_end=0.99 exploration.eps_init=0.2 env.preference_low=0.5 \
  eval.beta=50 eval.preference=0.9 collector.total_frames=8000000 checkpoint_every=10
