#!/bin/bash
# the shipped model's execution temperature on the validation sets (network lam 0.8), one core;
# sets as in benchmarks/README "Where the shipped model fails"; SETS=... BETAS=... to change
cd "$(git rev-parse --show-toplevel)"; export OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1
for v in ${SETS:-val30 val20}; do for b in ${BETAS:-50 30 20 15 10 5 2 1}; do
  taskset -c 0 maif evaluate solver=mfceq solver.preference=0.8 solver.beta=$b \
    instances=sets/$v out=runs/beta/$v/b$b overwrite=true progress=false > /dev/null 2>&1
  python3 -c "import json,sys;s=json.load(open(sys.argv[1]));print(sys.argv[2], sys.argv[3], 'success %.3f MIX(0.5) %s' % (s['success_rate'], s.get('MIX(0.5)')))" runs/beta/$v/b$b/summary.json $v $b
done; done
