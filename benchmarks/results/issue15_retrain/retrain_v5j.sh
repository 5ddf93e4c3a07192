#!/bin/bash
# issue 15, leg v5j (2026-12-25, seventeenth session, core ${CORE:-0}): leg v5i (the fifth model
# before calibration, v5d_2255.pt, its Adam moments, optim.lr=1e-4, preferences lam in [0.1, 1],
# eps annealed 0.2 -> 0.1 over 300 k frames, loss.target_tau=0.001) with one change, two sampled
# preferences per transition instead of eight (loss.num_preferences=2, so 3 envelope candidates
# with the transition's own): in the fallen legs the envelope target's optimism (its max over the
# candidate preferences) rose from 0.61 to 0.71-0.85, and a max over fewer candidates is less
# biased upwards. buffer.storage=memmap keeps the replay data out of the process's memory (the
# samples are the same), so that this leg fits beside another on the 23 GiB machine.
cd "$(git rev-parse --show-toplevel)"
D=demos
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c ${CORE:-0} maif train experiment=default out_dir=runs/v5j \
  init_from=benchmarks/results/issue15_retrain/v5d_2255.pt init_optimizer=true seed=70 optim.lr=1e-4 progress=false env.num_envs=64 \
  'curriculum.levels=[{map_size:[32,48,64],num_agents:[10,20,30],layout:[paper,scattered]}]' \
  loss.homotopy_updates=1 loss.homotopy_end=0.99 loss.target_tau=0.001 loss.num_preferences=2 exploration.eps_init=0.2 \
  model.still_steps=8 env.preference_low=0.1 buffer.size=30000 buffer.storage=memmap \
  "demo.dataset=[$D/still_teach32_m10,$D/still_teach32_m20,$D/esc_teach32_m30,$D/esc_teach48_m20,$D/esc_teach64_m30]" demo.ratio=0.5 \
  demo.goal_margin=0.1 demo.stall_patience=3 demo.stall_weight=50 \
  eval.beta=50 eval.preference=0.65 eval.every=60 eval.num_episodes=0 \
  'eval.instances=[sets/v32_m30,sets/v64_m30,sets/val20]' eval.best=heldout/success_rate \
  collector.total_frames=8000000 checkpoint_every=10
