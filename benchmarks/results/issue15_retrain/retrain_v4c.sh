#!/bin/bash
# issue 15, leg v4c (2026-12-19, sixth session, core 1): the third shipped model fine-tuned on ONE
# level that rehearses every team size and both layouts: 32x32 with 10, 20 and 30 agents
# (num_agents a list: one collector and one replay buffer per team size, batches in turn), paper +
# scattered in every batch, lam from [0.8, 1) widening to [0, 1) over 300 k frames, epsilon 0.1 -> 0.1 (the recipe of the third model's leg v2h; v4a, with epsilon 0.5 and lam [0.5, 1), fell to 0.06-0.25 at lam 0.9 within 320 k frames and was stopped). Every earlier leg lost what its level did not
# rehearse (layout or team size) within ~600 k frames.
cd "$(git rev-parse --show-toplevel)"
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c ${CORE:-1} maif train experiment=default out_dir=runs/v4c \
  init_from=src/maif/checkpoints/mfceq.pt seed=41 progress=false env.num_envs=64 \
  'curriculum.levels=[{map_size:32,num_agents:[10,20,30],layout:[paper,scattered]}]' \
  loss.homotopy_updates=1 loss.homotopy_end=0.99 exploration.eps_init=0.1 env.preference_low=0.8 env.preference_widen_frames=300000 \
  eval.beta=50 eval.preference=0.9 collector.total_frames=8000000 checkpoint_every=10
