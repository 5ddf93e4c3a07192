#!/bin/bash
# usage: rollout_runtime.sh SRC OUT.csv : the learned solver's planning time per instance on the
# nine Table II sets (100 cached instances each, from paper_tables.py), the shipped model at
# solver.mix_lambda=0.5, one thread on core ${CORE:-1}, with the maif source tree SRC (a checkout's src/,
# so two revisions run on the same machine state); one CSV line per set: set, success,
# runtime_s (mean over the instances; one batched rollout / instances).
src=$1; out=$2
cd "$(git rev-parse --show-toplevel)"
export OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1
for L in 32 48 64; do for M in 10 20 30; do
  set=L${L}_f9_M${M}_d0.1_n100_s0; dir=$(mktemp -d)
  PYTHONPATH=$src taskset -c ${CORE:-1} python3 -m maif.cli evaluate solver=mfceq solver.mix_lambda=0.5 \
    instances=benchmarks/.cache/instances/$set out=$dir/e progress=false > /dev/null 2>&1
  python3 -c "import json,sys;s=json.load(open(sys.argv[1]));print(sys.argv[2], s['success_rate'], '%.4f' % s['runtime_s_all'], sep=',')" \
    $dir/e/summary.json $set | tee -a $out
  rm -rf $dir
done; done
