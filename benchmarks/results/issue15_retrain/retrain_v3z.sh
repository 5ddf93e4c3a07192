#!/bin/bash
# issue 15, leg v3z (2026-12-18, fifth session, core 0, 35 minutes): the third shipped model
# fine-tuned on MIXED levels from the start (paper + scattered 32x32 / 10), lam in [0.5, 1):
# every scattered leg so far started from a scattered-only phase (v3s) that forgot the paper
# layout; here the paper layout is rehearsed from the first batch. v3s needed ~420 k frames of
# scattered-only data before it solved any scattered instance.
cd "$(git rev-parse --show-toplevel)"
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c 0 maif train experiment=default out_dir=runs/v3z \
  init_from=src/maif/checkpoints/mfceq.pt seed=23 progress=false env.num_envs=64 \
  'curriculum.levels=[{map_size:32,num_agents:10,layout:[paper,scattered]}]' \
  loss.homotopy_updates=1 loss.homotopy_end=0.99 exploration.eps_init=0.5 env.preference_low=0.5 \
  eval.beta=50 eval.preference=0.9 collector.total_frames=8000000 checkpoint_every=10
