#!/bin/bash
# issue 15, leg v3u (2026-12-18, fourth session, core 0, from 16:53): v3s's 16:50 checkpoint
# (530 k frames on scattered 32x32 / 10 only: valsc48 success 0.79 at lam 0.95, but val32b 0.00
# at lam 0.8 -- the paper layout is forgotten) fine-tuned on MIXED levels (paper corners and
# scattered starts in every batch), lam in [0.8, 1), v2h's homotopy_end=0.99: can one network
# hold both layouts once each is learned?
cd "$(git rev-parse --show-toplevel)"
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c 0 maif train experiment=default out_dir=runs/v3u \
  init_from=runs/sel/v3s_b.pt seed=13 progress=false env.num_envs=64 \
  'curriculum.levels=[{map_size:32,num_agents:10,layout:[paper,scattered]},{map_size:32,num_agents:20,layout:[paper,scattered]}]' \
  curriculum.threshold=0.85 loss.homotopy_updates=1 loss.homotopy_end=0.99 \
  exploration.eps_init=0.3 env.preference_low=0.8 \
  eval.beta=50 eval.preference=0.9 collector.total_frames=8000000 checkpoint_every=10
