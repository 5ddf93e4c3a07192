#!/bin/bash
# issue 15, leg v3x (2026-12-18, fifth session, core 0): a fresh run from v3s's last checkpoint
# (weights only) on mixed levels from the start, 32x32 / 10 -> 20 -> 30 (paper + scattered in
# every batch), with a preference curriculum that widens lam's range from [0.9, 1) towards [0, 1)
# over 2 M frames (0.45 at 1 M): v3s trained at lam >= 0.9 only and lost the paper layout's formation; here
# the formation term is brought back gradually rather than at once (v3w).
cd "$(git rev-parse --show-toplevel)"
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c 0 maif train experiment=default out_dir=runs/v3x \
  init_from=benchmarks/results/issue15_retrain/v3s_last.pt seed=17 progress=false env.num_envs=64 \
  'curriculum.levels=[{map_size:32,num_agents:10,layout:[paper,scattered]},{map_size:32,num_agents:20,layout:[paper,scattered]},{map_size:32,num_agents:30,layout:[paper,scattered]}]' \
  curriculum.threshold=0.85 loss.homotopy_updates=1 loss.homotopy_end=0.99 \
  exploration.eps_init=0.2 env.preference_low=0.9 env.preference_widen_frames=2000000 \
  eval.beta=50 eval.preference=0.9 collector.total_frames=8000000 checkpoint_every=10
