#!/bin/bash
# issue 15, leg v5b (2026-12-24, fourteenth session, core ${CORE:-0}): leg v4x's recipe (stall rule
# with patience 3 and weight 5) continued from v4x's last checkpoint with one change, the lower
# margin for the seated agents (demo.goal_margin=0.1): the one-lever comparison of v5a's
# goal margin against v4x. Replaces leg v4z (demo.margin=0.2 for all, weight 50), stopped at
# 0.48 M frames when its training evaluations fell (success 0.54 -> 0.41 over its first 40).
cd "$(git rev-parse --show-toplevel)"
D=demos
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c ${CORE:-0} maif train experiment=default out_dir=runs/v5b \
  init_from=benchmarks/results/issue15_retrain/v4x_last.pt seed=65 progress=false env.num_envs=64 \
  'curriculum.levels=[{map_size:[32,48,64],num_agents:[10,20,30],layout:[paper,scattered]}]' \
  loss.homotopy_updates=1 loss.homotopy_end=0.99 exploration.eps_init=0.2 \
  model.still_steps=8 env.preference_low=0.5 buffer.size=30000 \
  "demo.dataset=[$D/still_teach32_m10,$D/still_teach32_m20,$D/esc_teach32_m30,$D/esc_teach48_m20,$D/esc_teach64_m30]" demo.ratio=0.5 \
  demo.goal_margin=0.1 demo.stall_patience=3 demo.stall_weight=5 \
  eval.beta=50 eval.preference=0.9 collector.total_frames=8000000 checkpoint_every=10
