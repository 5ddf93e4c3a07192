#!/bin/bash
# issue 15, leg v2b (2026-12-18, third session, core 1): v2d's recipe (paired: same start, same
# seed) with one change, loss.value_max=[null,0.0] -- the envelope target clips every agent's
# formation value Q2 to its bound 0 (the reward -F^i is never positive; on v2d's snapshots Q2
# drifts from -6.6 to +2.9 and the collapse starts as it turns positive), in the target and in
# the selecting network.
cd "$(git rev-parse --show-toplevel)"
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c 1 maif train experiment=default env.num_envs=16 out_dir=runs/v2b \
  init_from=runs/mfceq_v1.pt seed=3 progress=false \
  'curriculum.levels=[{map_size:32,num_agents:10},{map_size:32,num_agents:20},{map_size:48,num_agents:16},{map_size:32,num_agents:30}]' \
  curriculum.threshold=0.95 loss.homotopy_updates=1 'loss.value_max=[null,0.0]' exploration.eps_init=0.1 \
  env.preference_low=0.8 env.preference_widen_frames=300000 \
  eval.beta=50 eval.preference=0.8 collector.total_frames=8000000 checkpoint_every=10
