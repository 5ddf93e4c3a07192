#!/bin/bash
# issue 15, leg v3w (2026-12-18, fifth session, core 1): v3s resumed from its last checkpoint
# (1.91 M frames, mixed paper + scattered 32x32 / 20; valsc48 0.85 at lam 0.8, val32b 0.97, the
# movingai group's 100 test instances 0.71) with lam's range widened from [0.9, 1) to [0.5, 1):
# v3s lost the paper layout's formation (val32b MIX(0.5) 52.3, F_avg 47.3 vs the shipped 33.0,
# 18.8) while its behaviour lam never went below 0.9, where the formation term barely weighs.
# The run directory is a copy of v3s's, so v3s's own record stays as it ended.
cd "$(git rev-parse --show-toplevel)"
if [ ! -d runs/v3w ]; then
  mkdir -p runs/v3w/checkpoints
  cp benchmarks/results/issue15_retrain/v3s_last.pt runs/v3w/checkpoints/last.pt
fi
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c 1 maif train resume=runs/v3w out_dir=runs/v3w \
  env.preference_low=0.5 progress=false
