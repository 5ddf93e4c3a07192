#!/bin/bash
# issue 15, leg v5e (2026-12-25, sixteenth session, core ${CORE:-1}): leg v5d's recipe (demo.goal_margin
# 0.1, stall rule patience 3 weight 50, training preferences lam in [0.1, 1]) continued from the fifth
# shipped model before calibration (v5d_2255.pt, 276 k frames into v5d) at a third of the learning rate
# (optim.lr=1e-4; 3e-4 in every leg before): v5d gained within 276 k frames and then fell while the
# vector loss L_A doubled. Does a smaller step keep the gain (v5c's question, lost with its machine)?
cd "$(git rev-parse --show-toplevel)"
D=demos
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c ${CORE:-1} maif train experiment=default out_dir=runs/v5e \
  init_from=benchmarks/results/issue15_retrain/v5d_2255.pt seed=67 optim.lr=1e-4 progress=false env.num_envs=64 \
  'curriculum.levels=[{map_size:[32,48,64],num_agents:[10,20,30],layout:[paper,scattered]}]' \
  loss.homotopy_updates=1 loss.homotopy_end=0.99 exploration.eps_init=0.2 \
  model.still_steps=8 env.preference_low=0.1 buffer.size=30000 \
  "demo.dataset=[$D/still_teach32_m10,$D/still_teach32_m20,$D/esc_teach32_m30,$D/esc_teach48_m20,$D/esc_teach64_m30]" demo.ratio=0.5 \
  demo.goal_margin=0.1 demo.stall_patience=3 demo.stall_weight=50 \
  eval.beta=50 eval.preference=0.9 collector.total_frames=8000000 checkpoint_every=10
