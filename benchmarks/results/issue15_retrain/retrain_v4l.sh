#!/bin/bash
# issue 15, leg v4l (2026-12-20, ninth session, core 0): the fourth model's own snapshot
# (v4h 01:52, results/issue15_retrain/v4h_200152.pt, uncalibrated) on v4h's level, demonstrations
# and recipe (retrain_v4h.sh), with demo.ratio 0.75 instead of v4h's 0.5 (0.25 -> 0.5 helped on five of six check sets).
cd "$(git rev-parse --show-toplevel)"
D=demos
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c ${CORE:-0} maif train experiment=default out_dir=runs/v4l \
  init_from=benchmarks/results/issue15_retrain/v4h_200152.pt seed=51 progress=false env.num_envs=64 \
  'curriculum.levels=[{map_size:[32,48,64],num_agents:[10,20,30],layout:[paper,scattered]}]' \
  loss.homotopy_updates=1 loss.homotopy_end=0.99 exploration.eps_init=0.2 env.preference_low=0.5 \
  "demo.dataset=[$D/teach32_m10,$D/teach32_m20,$D/teach32_m30,$D/teach48_m20,$D/teach64_m30]" demo.ratio=0.75 \
  eval.beta=50 eval.preference=0.9 collector.total_frames=8000000 checkpoint_every=10
