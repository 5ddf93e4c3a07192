#!/bin/bash
# issue 15, leg v4h (2026-12-20, eighth session, core 0): v4f's last checkpoint (962 k frames; the
# paper layout kept on 32x32 at the third model's level while the scattered one is learned, but
# 48x48 / 20 and 64x64 / 30 below it) on a level that adds the 48x48 and 64x64 maps to the 32x32
# ones (every team size 10 / 20 / 30, both layouts), with the teacher's (the third model's) own
# plans on the two Table II settings it lacked beside v4f's 32x32 ones, demo.ratio 0.5:
#   maif generate map_size=48 formation_size=9 agents=20 num=80 seed=7000 out=sets/t48_m20
#   maif generate map_size=64 formation_size=9 agents=30 num=100 seed=7000 out=sets/t64_m30
#   maif demonstrate instances=sets/tS_mM out=demos/teachS_mM \
#     solvers="mfceq(preference=0.65),mfceq(preference=0.9)" 'preferences=[0.65,0.9]' \
#     experiment=default copies=each
# (teach32_m10/m20/m30: retrain_v4f.sh; teach48_m20: 13,038 rows of 75 of 80 instances;
# teach64_m30: 12,022 rows of 44 of 100 instances, the ones the teacher solves)
cd "$(git rev-parse --show-toplevel)"
D=demos
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c ${CORE:-0} maif train experiment=default out_dir=runs/v4h \
  init_from=benchmarks/results/issue15_retrain/v4f_last.pt seed=48 progress=false env.num_envs=64 \
  'curriculum.levels=[{map_size:[32,48,64],num_agents:[10,20,30],layout:[paper,scattered]}]' \
  loss.homotopy_updates=1 loss.homotopy_end=0.99 exploration.eps_init=0.2 env.preference_low=0.5 \
  "demo.dataset=[$D/teach32_m10,$D/teach32_m20,$D/teach32_m30,$D/teach48_m20,$D/teach64_m30]" demo.ratio=0.5 \
  eval.beta=50 eval.preference=0.9 collector.total_frames=8000000 checkpoint_every=10
