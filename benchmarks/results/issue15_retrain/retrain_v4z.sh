#!/bin/bash
# issue 15, leg v4z (2026-12-24, fourteenth session, core ${CORE:-0}): leg v4x (the escape's
# demonstrations with the margin's stall rule) from v4x's last checkpoint, with the margin lowered
# from DQfD's 0.8 to 0.2 and the stall weight raised to 50 (v4y's). The stall probe found every
# demo-trained model waiting on its goal by a gap of ~0.8 = demo.margin (the teachers' seated
# agents always wait), against ~0.15 for the models trained without demonstrations; v4y's rule
# (w = 50) closed that gap only slowly (0.83 -> 0.62 in 2 M frames). Here the gap the margin
# demands is 0.2 everywhere, so a move beside a stuck agent needs far less to win.
cd "$(git rev-parse --show-toplevel)"
D=demos
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c ${CORE:-0} maif train experiment=default out_dir=runs/v4z \
  init_from=benchmarks/results/issue15_retrain/v4x_last.pt seed=63 progress=false env.num_envs=64 \
  'curriculum.levels=[{map_size:[32,48,64],num_agents:[10,20,30],layout:[paper,scattered]}]' \
  loss.homotopy_updates=1 loss.homotopy_end=0.99 exploration.eps_init=0.2 \
  model.still_steps=8 env.preference_low=0.5 buffer.size=30000 \
  "demo.dataset=[$D/still_teach32_m10,$D/still_teach32_m20,$D/esc_teach32_m30,$D/esc_teach48_m20,$D/esc_teach64_m30]" demo.ratio=0.5 \
  demo.margin=0.2 demo.stall_patience=3 demo.stall_weight=50 \
  eval.beta=50 eval.preference=0.9 collector.total_frames=8000000 checkpoint_every=10
