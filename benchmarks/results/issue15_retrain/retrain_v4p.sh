#!/bin/bash
# issue 15, leg v4p (2026-12-20, tenth session, core 1): a longer discount. The ninth session
# measured the 30-agent failures as the policy's own waits (shield_diagnosis.txt): an agent
# behind seated ones gains nothing by leaving the formation to go round. At gamma 0.95 (every
# leg so far) the +3 team bonus 20 steps away is worth 3 * 0.95^20 = 1.08, at 0.98 it is 2.00
# (40 steps: 0.39 vs 1.34), so a detour that costs formation for a few steps can pay. The
# shipped model's snapshot (v4h 01:52, results/issue15_retrain/v4h_200152.pt, uncalibrated) on
# v4h's level, recipe and demonstrations (retrain_v4h.sh), loss.gamma=0.98 the one change.
cd "$(git rev-parse --show-toplevel)"
D=demos
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c ${CORE:-1} maif train experiment=default out_dir=runs/v4p \
  init_from=benchmarks/results/issue15_retrain/v4h_200152.pt seed=53 progress=false env.num_envs=64 \
  'curriculum.levels=[{map_size:[32,48,64],num_agents:[10,20,30],layout:[paper,scattered]}]' \
  loss.homotopy_updates=1 loss.homotopy_end=0.99 loss.gamma=0.98 exploration.eps_init=0.2 env.preference_low=0.5 \
  "demo.dataset=[$D/teach32_m10,$D/teach32_m20,$D/teach32_m30,$D/teach48_m20,$D/teach64_m30]" demo.ratio=0.5 \
  eval.beta=50 eval.preference=0.9 collector.total_frames=8000000 checkpoint_every=10
