#!/bin/bash
# issue 15, leg v2h (2026-12-18, third session, core 0): v2d's recipe (paired: same start, same
# seed) with one change, loss.homotopy_end=0.99 -- keep 1 % of the vector TD loss L_A beside the
# scalarised L_B. On v2d's snapshots the formation component Q2 (a sum of -F^i <= 0) drifts from
# -6.6 to +2.9 on fixed states and the collapse starts as it turns positive (benchmarks/README);
# L_B alone does not pin the vector components. L_A (squared, ~1,000) vs L_B (absolute, ~4): at
# zeta 0.99 their gradients are of one order (0.01 * 2 * 30 vs 1), at v2z's 0.5 L_A dominated.
cd "$(git rev-parse --show-toplevel)"
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c 0 maif train experiment=default env.num_envs=16 out_dir=runs/v2h \
  init_from=runs/mfceq_v1.pt seed=3 progress=false \
  'curriculum.levels=[{map_size:32,num_agents:10},{map_size:32,num_agents:20},{map_size:48,num_agents:16},{map_size:32,num_agents:30}]' \
  curriculum.threshold=0.95 loss.homotopy_updates=1 loss.homotopy_end=0.99 exploration.eps_init=0.1 \
  env.preference_low=0.8 env.preference_widen_frames=300000 \
  eval.beta=50 eval.preference=0.8 collector.total_frames=8000000 checkpoint_every=10
