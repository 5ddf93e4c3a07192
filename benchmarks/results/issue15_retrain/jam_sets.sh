#!/bin/bash
# issue 15, nineteenth session (core ${CORE:-1}): the jam sets of leg v5o. 400 new 30-agent
# instances per Table II map size (seeds 2501-2503; the tables' test sets are seed 0), the fifth
# model's policy at lam 0.65, beta 50 on each, and from every failed rollout the positions at
# the onset of its final stall and 16 steps before (jam_starts.py).
set -e
cd "$(git rev-parse --show-toplevel)"
export OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1
T="taskset -c ${CORE:-1}"
seed=2500
for L in 32 48 64; do
  seed=$((seed + 1))
  [ -d sets/jamsrc/L${L}_M30 ] || $T maif generate map_size=$L formation_size=9 agents=30 num=400 seed=$seed out=sets/jamsrc/L${L}_M30
  [ -d sets/jam/L${L}_M30 ] || $T python3 benchmarks/results/issue15_retrain/jam_starts.py \
    benchmarks/results/issue15_retrain/v5d_2255.pt sets/jamsrc/L${L}_M30 sets/jam/L${L}_M30
done
# held-out jams (no leg trains on them): 200 new instances per map size, seeds 2601-2603
seed=2600
for L in 32 48 64; do
  seed=$((seed + 1))
  [ -d sets/jamsrc_val/L${L}_M30 ] || $T maif generate map_size=$L formation_size=9 agents=30 num=200 seed=$seed out=sets/jamsrc_val/L${L}_M30
  [ -d sets/jam_val/L${L}_M30 ] || $T python3 benchmarks/results/issue15_retrain/jam_starts.py \
    benchmarks/results/issue15_retrain/v5d_2255.pt sets/jamsrc_val/L${L}_M30 sets/jam_val/L${L}_M30
done
