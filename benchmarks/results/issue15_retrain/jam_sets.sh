#!/bin/bash
# issue 15, nineteenth session (core ${CORE:-1}): the jam sets of legs v5o / v5p. New 30-agent
# instances per Table II map size, the fifth model's policy at lam 0.65, beta 50 on each, and
# from every failed rollout the positions at the onset of its final stall and 16 steps before
# (jam_starts.py). sets/jam: 400 instances per size (seeds 2501-2503), the legs' training jams;
# sets/jam_val: 200 per size (seeds 2601-2603), held-out jams no leg trains on (jam_solve.py).
set -e
cd "$(git rev-parse --show-toplevel)"
export OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1
T="taskset -c ${CORE:-1}"
jams() {  # SRC OUT NUM FIRST_SEED
  local seed=$(($4 - 1))
  for L in 32 48 64; do
    seed=$((seed + 1))
    [ -d $1/L${L}_M30 ] || $T maif generate map_size=$L formation_size=9 agents=30 num=$3 seed=$seed out=$1/L${L}_M30
    [ -d $2/L${L}_M30 ] || $T python3 benchmarks/results/issue15_retrain/jam_starts.py \
      benchmarks/results/issue15_retrain/v5d_2255.pt $1/L${L}_M30 $2/L${L}_M30
  done
}
jams sets/jamsrc sets/jam 400 2501
jams sets/jamsrc_val sets/jam_val 200 2601
