#!/bin/bash
# issue 15, leg v5g (2026-12-25, sixteenth session, core ${CORE:-1}): leg v5e again (the fifth model
# before calibration, v5d_2255.pt, optim.lr=1e-4, training preferences lam in [0.1, 1]) with one
# change, init_optimizer=true: the fine-tune starts from v5d's trained Adam moments instead of a
# fresh Adam, whose first ~1000 steps move every weight by about lr (the trained moments move the
# median weight by 0.02 lr). v5e fell within 220 k frames. Held-out sets and best.pt as in v5f.
cd "$(git rev-parse --show-toplevel)"
D=demos
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c ${CORE:-1} maif train experiment=default out_dir=runs/v5g \
  init_from=benchmarks/results/issue15_retrain/v5d_2255.pt init_optimizer=true seed=67 optim.lr=1e-4 progress=false env.num_envs=64 \
  'curriculum.levels=[{map_size:[32,48,64],num_agents:[10,20,30],layout:[paper,scattered]}]' \
  loss.homotopy_updates=1 loss.homotopy_end=0.99 exploration.eps_init=0.2 \
  model.still_steps=8 env.preference_low=0.1 buffer.size=30000 \
  "demo.dataset=[$D/still_teach32_m10,$D/still_teach32_m20,$D/esc_teach32_m30,$D/esc_teach48_m20,$D/esc_teach64_m30]" demo.ratio=0.5 \
  demo.goal_margin=0.1 demo.stall_patience=3 demo.stall_weight=50 \
  eval.beta=50 eval.preference=0.65 eval.every=60 eval.num_episodes=0 \
  'eval.instances=[sets/v32_m30,sets/v64_m30,sets/val20]' eval.best=heldout/success_rate \
  collector.total_frames=8000000 checkpoint_every=10
