#!/bin/bash
# issue 15, leg v5k (2026-12-25, seventeenth session, core ${CORE:-0}): leg v5i (the fifth model
# before calibration, v5d_2255.pt, its Adam moments, preferences lam in [0.1, 1], eps annealed
# 0.2 -> 0.1 over 300 k frames, loss.target_tau=0.001) at v5d's learning rate, optim.lr=3e-4
# (1e-4 in v5e-v5j): v5i and v5j held with the slower target network for 860 k / 490 k frames
# but did not gain on the start; v5d, at 3e-4 with tau 0.005, gained on the 30-agent sets over
# its first 276 k frames before it fell. Does the slower target let the larger step gain and
# hold? buffer.storage=memmap as in v5j, so that the leg fits beside v5i.
cd "$(git rev-parse --show-toplevel)"
D=demos
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c ${CORE:-0} maif train experiment=default out_dir=runs/v5k \
  init_from=benchmarks/results/issue15_retrain/v5d_2255.pt init_optimizer=true seed=70 optim.lr=3e-4 progress=false env.num_envs=64 \
  'curriculum.levels=[{map_size:[32,48,64],num_agents:[10,20,30],layout:[paper,scattered]}]' \
  loss.homotopy_updates=1 loss.homotopy_end=0.99 loss.target_tau=0.001 exploration.eps_init=0.2 \
  model.still_steps=8 env.preference_low=0.1 buffer.size=30000 buffer.storage=memmap \
  "demo.dataset=[$D/still_teach32_m10,$D/still_teach32_m20,$D/esc_teach32_m30,$D/esc_teach48_m20,$D/esc_teach64_m30]" demo.ratio=0.5 \
  demo.goal_margin=0.1 demo.stall_patience=3 demo.stall_weight=50 \
  eval.beta=50 eval.preference=0.65 eval.every=60 eval.num_episodes=0 \
  'eval.instances=[sets/v32_m30,sets/v64_m30,sets/val20]' eval.best=heldout/success_rate \
  collector.total_frames=8000000 checkpoint_every=10
