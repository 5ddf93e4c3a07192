#!/bin/bash
# issue 15 retrain, candidate v3c (2026-12-18 session 2, 10:32, core 1): the shipped second model
# (v2d 235 k snapshot; runs/shipped_v2.pt = git show 6767cdb:src/maif/checkpoints/mfceq.pt) fine-tuned at the learning rate 1e-4 (v2L's stable rate) on the team
# sizes it never trained on: 32x32 / 30, then 64x64 / 30; lam ~ U[0, 1) (no preference curriculum)
cd "$(git rev-parse --show-toplevel)"
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c 1 maif train experiment=default env.num_envs=16 out_dir=runs/v3c \
  init_from=runs/shipped_v2.pt seed=5 optim.lr=1e-4 progress=false \
  'curriculum.levels=[{map_size:32,num_agents:30},{map_size:64,num_agents:30}]' \
  curriculum.threshold=0.9 loss.homotopy_updates=1 exploration.eps_init=0.1 \
  eval.beta=50 eval.preference=0.8 collector.total_frames=8000000 checkpoint_every=10
