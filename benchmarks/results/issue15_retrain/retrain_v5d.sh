#!/bin/bash
# issue 15, leg v5d (2026-12-24, fifteenth session, core ${CORE:-1}): leg v5a's recipe (demo.goal_margin
# 0.1, stall rule patience 3 weight 50) continued from v5a's 814 k snapshot (v5a_2014.pt, the fifth
# shipped model before calibration) with the training preferences widened back to lam in [0.1, 1]
# (env.preference_low=0.1; 0.5 in every leg since v4b): the fifth model solves none of the Fig. 4
# sweep's instances at network lam 0.1-0.4 (the fourth: 0.75-0.89), which v4u -> v4x -> v5a lost in
# ~3.5 M frames at lam >= 0.5. The demonstrations of v5a (regenerated on a fresh machine with the
# commands of retrain_v4t.sh and make_demos_esc.sh, the teacher of the escape's plans the fourth model).
cd "$(git rev-parse --show-toplevel)"
D=demos
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c ${CORE:-1} maif train experiment=default out_dir=runs/v5d \
  init_from=benchmarks/results/issue15_retrain/v5a_2014.pt seed=66 progress=false env.num_envs=64 \
  'curriculum.levels=[{map_size:[32,48,64],num_agents:[10,20,30],layout:[paper,scattered]}]' \
  loss.homotopy_updates=1 loss.homotopy_end=0.99 exploration.eps_init=0.2 \
  model.still_steps=8 env.preference_low=0.1 buffer.size=30000 \
  "demo.dataset=[$D/still_teach32_m10,$D/still_teach32_m20,$D/esc_teach32_m30,$D/esc_teach48_m20,$D/esc_teach64_m30]" demo.ratio=0.5 \
  demo.goal_margin=0.1 demo.stall_patience=3 demo.stall_weight=50 \
  eval.beta=50 eval.preference=0.9 collector.total_frames=8000000 checkpoint_every=10
