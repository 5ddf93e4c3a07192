#!/bin/bash
# issue 15 retrain, candidate v2s (2026-12-18, 08:34, core 0): v2d's 08:31 snapshot fine-tuned on
# scattered-start instances (the MovingAI-style layout) with v2d's recipe, to see whether one
# model can learn them without losing the paper layout
cd "$(git rev-parse --show-toplevel)"
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c 0 maif train experiment=default env.num_envs=16 out_dir=runs/v2s \
  init_from=runs/v2d/snap/0831.pt seed=4 progress=false \
  'curriculum.levels=[{map_size:32,num_agents:10,layout:scattered}]' \
  loss.homotopy_updates=1 exploration.eps_init=0.1 \
  env.preference_low=0.8 env.preference_widen_frames=300000 \
  eval.beta=50 eval.preference=0.8 collector.total_frames=8000000 checkpoint_every=10
