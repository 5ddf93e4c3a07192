#!/bin/bash
# usage: eval_legs.sh NAME CHECKPOINT CORE : `maif evaluate` (the solver's Boltzmann policy,
# beta 50) of a leg's checkpoint at network lam 0.8 and 0.95 on the scattered validation set
# valsc48 and at 0.8 on the paper-layout val32b; one line per run appended to
# runs/sel/legs4.csv (name, set, lam, success, MIX(0.5), makespan, F_avg). The sets:
#   maif generate layout=scattered map_size=32 agents=10 num=48 seed=909 out=sets/valsc48
#   maif generate map_size=32 formation_size=9 agents=10 num=32 seed=202 out=sets/val32b
cd "$(git rev-parse --show-toplevel)"
name=$1; ck=$2; core=${3:-0}; mkdir -p runs/sel
for run in valsc48:0.8 valsc48:0.95 val32b:0.8; do
  set=${run%%:*}; lam=${run##*:}; out=runs/sel/e4_$name/${set}_$lam
  OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 taskset -c "$core" nice -n 5 maif evaluate solver=mfceq \
    solver.checkpoint="$ck" solver.preference="$lam" instances=sets/$set out="$out" overwrite=true \
    progress=false > /dev/null 2>&1
  python3 -c "import json,sys; s=json.load(open(sys.argv[1])); print(','.join(map(str, [sys.argv[2], sys.argv[3], sys.argv[4], s['success_rate'], s.get('MIX(0.5)'), s.get('makespan'), s.get('F_avg')])))" \
    "$out/summary.json" "$name" "$set" "$lam" | tee -a runs/sel/legs4.csv
done
