#!/bin/bash
# issue 15, leg v5n (2026-12-25, eighteenth session, core ${CORE:-0}): is the network's width what
# holds the fine-tunes at the fifth model's level? Leg v5m's recipe (the fifth model before
# calibration, v5d_2255.pt, its Adam moments, optim.lr=1e-4, loss.target_tau=0.0005, lam in
# [0.1, 1]) with every width doubled (init_widen=true: maif.modules.widen_mfq_network grows the
# checkpoint's networks with the same Q-values, and Adam's moments with zeros for the new weights).
cd "$(git rev-parse --show-toplevel)"
D=demos
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c ${CORE:-0} maif train experiment=default out_dir=runs/v5n \
  init_from=benchmarks/results/issue15_retrain/v5d_2255.pt init_widen=true init_optimizer=true seed=71 optim.lr=1e-4 progress=false env.num_envs=64 \
  'model.obs_channels=[32,64]' model.obs_features=256 'model.rel_channels=[32,64]' model.rel_features=128 \
  model.state_features=256 model.hidden=256 \
  'curriculum.levels=[{map_size:[32,48,64],num_agents:[10,20,30],layout:[paper,scattered]}]' \
  loss.homotopy_updates=1 loss.homotopy_end=0.99 loss.target_tau=0.0005 exploration.eps_init=0.2 \
  model.still_steps=8 env.preference_low=0.1 buffer.size=30000 buffer.storage=memmap \
  "demo.dataset=[$D/still_teach32_m10,$D/still_teach32_m20,$D/esc_teach32_m30,$D/esc_teach48_m20,$D/esc_teach64_m30]" demo.ratio=0.5 \
  demo.goal_margin=0.1 demo.stall_patience=3 demo.stall_weight=50 \
  eval.beta=50 eval.preference=0.65 eval.every=60 eval.num_episodes=0 \
  'eval.instances=[sets/v32_m30,sets/v64_m30,sets/val20]' eval.best=heldout/success_rate \
  collector.total_frames=8000000 checkpoint_every=10
