#!/bin/bash
# issue 15, leg v5a (2026-12-24, fourteenth session, core ${CORE:-1}): leg v4z with the lower margin
# for the seated agents only (demo.goal_margin=0.1, DemonstrationMarginLoss(goal_margin=)); the
# agents off their goals keep DQfD's 0.8, which carries the planners' paths. Same start (v4x's
# last checkpoint), demonstrations and stall rule (patience 3, weight 50) as v4z.
cd "$(git rev-parse --show-toplevel)"
D=demos
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c ${CORE:-1} maif train experiment=default out_dir=runs/v5a \
  init_from=benchmarks/results/issue15_retrain/v4x_last.pt seed=64 progress=false env.num_envs=64 \
  'curriculum.levels=[{map_size:[32,48,64],num_agents:[10,20,30],layout:[paper,scattered]}]' \
  loss.homotopy_updates=1 loss.homotopy_end=0.99 exploration.eps_init=0.2 \
  model.still_steps=8 env.preference_low=0.5 buffer.size=30000 \
  "demo.dataset=[$D/still_teach32_m10,$D/still_teach32_m20,$D/esc_teach32_m30,$D/esc_teach48_m20,$D/esc_teach64_m30]" demo.ratio=0.5 \
  demo.goal_margin=0.1 demo.stall_patience=3 demo.stall_weight=50 \
  eval.beta=50 eval.preference=0.9 collector.total_frames=8000000 checkpoint_every=10
