#!/bin/bash
# issue 15, leg v4u (2026-12-24, twelfth session, core ${CORE:-0}): leg v4t without the stall escape
# in the behaviour policy: the stall counters as a network input only (model.still_steps=8), to
# tell the two levers of v4t apart (v4r: the escape alone). Everything else as retrain_v4t.sh
# (the same snapshot, level, recipe and demonstrations with the counters).
cd "$(git rev-parse --show-toplevel)"
D=demos
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c ${CORE:-0} maif train experiment=default out_dir=runs/v4u \
  init_from=benchmarks/results/issue15_retrain/v4h_200152.pt seed=58 progress=false env.num_envs=64 \
  'curriculum.levels=[{map_size:[32,48,64],num_agents:[10,20,30],layout:[paper,scattered]}]' \
  loss.homotopy_updates=1 loss.homotopy_end=0.99 exploration.eps_init=0.2 \
  model.still_steps=8 env.preference_low=0.5 buffer.size=30000 \
  "demo.dataset=[$D/still_teach32_m10,$D/still_teach32_m20,$D/still_teach32_m30,$D/still_teach48_m20,$D/still_teach64_m30]" demo.ratio=0.5 \
  eval.beta=50 eval.preference=0.9 collector.total_frames=8000000 checkpoint_every=10
