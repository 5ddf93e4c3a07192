#!/bin/bash
# issue 15, leg v4g (2026-12-19, seventh session, core 1): leg v4f's 22:26 snapshot (~220 k frames of
# v4f's teacher demonstrations; scored closest to the third model so far, but 48x48 / 16 at 0.875
# against 1.000, a size no leg since v3 rehearsed) on a level that adds the 48x48 maps and a
# 16-agent team, with the teacher's 48x48 / 16 plans beside v4f's demonstrations:
#   maif generate map_size=48 formation_size=9 agents=16 num=60 seed=7000 out=sets/t48_m16
#   maif demonstrate instances=sets/t48_m16 out=demos/teach48_m16 \
#     solvers="mfceq(preference=0.65),mfceq(preference=0.9)" 'preferences=[0.65,0.9]' \
#     experiment=default copies=each
# (v4f_2226.pt: runs/v4f/snap/192226.pt, committed; the leg ran from an identical copy in runs/init/)
cd "$(git rev-parse --show-toplevel)"
D=demos
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c ${CORE:-1} maif train experiment=default out_dir=runs/v4g \
  init_from=benchmarks/results/issue15_retrain/v4f_2226.pt seed=47 progress=false env.num_envs=64 \
  'curriculum.levels=[{map_size:[32,48],num_agents:[10,16,20,30],layout:[paper,scattered]}]' \
  loss.homotopy_updates=1 loss.homotopy_end=0.99 exploration.eps_init=0.2 env.preference_low=0.5 \
  "demo.dataset=[$D/teach32_m10,$D/teach32_m20,$D/teach32_m30,$D/teach48_m16]" demo.ratio=0.25 \
  eval.beta=50 eval.preference=0.9 collector.total_frames=8000000 checkpoint_every=10
