#!/bin/bash
# issue 15, leg v4q (2026-12-20, tenth session, core 0): the yield lever on the fourth model.
# The 30-agent failures are stalls (shield_diagnosis.txt: off-goal agents waiting behind
# seated ones); exploration.yield_prob=0.1 (maif.modules.YieldExploration: a finished agent next
# to a stuck one steps aside with probability 0.1 per step) puts the move that ends such a stall
# into the data. It was last tried on the first model (leg v2y: training success up, then the
# collapse of that lineage). The shipped model's snapshot (results/issue15_retrain/v4h_200152.pt)
# on v4h's level, recipe and demonstrations (retrain_v4h.sh), gamma 0.95; the one other change is
# buffer.size=30000 (50000 in v4h), so that it fits beside leg v4p (10 GB) in 23 GiB.
cd "$(git rev-parse --show-toplevel)"
D=demos
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c ${CORE:-0} maif train experiment=default out_dir=runs/v4q \
  init_from=benchmarks/results/issue15_retrain/v4h_200152.pt seed=54 progress=false env.num_envs=64 \
  'curriculum.levels=[{map_size:[32,48,64],num_agents:[10,20,30],layout:[paper,scattered]}]' \
  loss.homotopy_updates=1 loss.homotopy_end=0.99 exploration.eps_init=0.2 exploration.yield_prob=0.1 \
  env.preference_low=0.5 buffer.size=30000 \
  "demo.dataset=[$D/teach32_m10,$D/teach32_m20,$D/teach32_m30,$D/teach48_m20,$D/teach64_m30]" demo.ratio=0.5 \
  eval.beta=50 eval.preference=0.9 collector.total_frames=8000000 checkpoint_every=10
