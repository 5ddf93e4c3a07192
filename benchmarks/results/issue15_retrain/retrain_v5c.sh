#!/bin/bash
# issue 15, leg v5c (2026-12-24, fifteenth session, core ${CORE:-1}): leg v5a's recipe (demo.goal_margin
# 0.1, stall rule patience 3 weight 50) continued from v5a's 814 k candidate (v5a_2014.pt) at a third of
# the learning rate (optim.lr=1e-4, 3e-4 before), to test whether a smaller step keeps the 30-agent
# gain that v5a's later snapshots lost.
cd "$(git rev-parse --show-toplevel)"
D=demos
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c ${CORE:-1} maif train experiment=default out_dir=runs/v5c \
  init_from=benchmarks/results/issue15_retrain/v5a_2014.pt seed=65 optim.lr=1e-4 progress=false env.num_envs=64 \
  'curriculum.levels=[{map_size:[32,48,64],num_agents:[10,20,30],layout:[paper,scattered]}]' \
  loss.homotopy_updates=1 loss.homotopy_end=0.99 exploration.eps_init=0.2 \
  model.still_steps=8 env.preference_low=0.5 buffer.size=30000 \
  "demo.dataset=[$D/still_teach32_m10,$D/still_teach32_m20,$D/esc_teach32_m30,$D/esc_teach48_m20,$D/esc_teach64_m30]" demo.ratio=0.5 \
  demo.goal_margin=0.1 demo.stall_patience=3 demo.stall_weight=50 \
  eval.beta=50 eval.preference=0.9 collector.total_frames=8000000 checkpoint_every=10
