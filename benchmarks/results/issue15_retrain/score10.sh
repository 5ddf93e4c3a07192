#!/bin/bash
# usage: score10.sh NAME CHECKPOINT CORE (tenth session): select3.sh (calibration on cal32 and
# valsc48, then mix_lambda=0.5 on val32b, val20, val48, val30b and the movingai group's 100
# instances), then mix_lambda=0.5 on the two 30-agent validation sets of the stall probe
# (sets/v32_m30, sets/v64_m30: `maif generate map_size=32|64 formation_size=9 agents=30 num=50
# seed=8000`), kept apart from Table II's sets; one CSV line per set in runs/sel/selection2.csv.
name=$1; ck=$2; core=$3
cd "$(git rev-parse --show-toplevel)"
export OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1
benchmarks/results/issue15_retrain/select3.sh $name $ck $core > /dev/null
for v in v32_m30 v64_m30; do
  taskset -c $core maif evaluate solver=mfceq solver.checkpoint=runs/sel/$name/cal2.pt solver.mix_lambda=0.5 \
    instances=sets/$v out=runs/sel/$name/mix_$v overwrite=true progress=false > /dev/null 2>&1
  python3 -c "import json,sys;s=json.load(open(sys.argv[1]));print(','.join([sys.argv[2],sys.argv[3],'%.3f'%s['success_rate']]+[str(s.get(k)) for k in ('makespan','F_avg','MIX(0.5)')]))" \
    runs/sel/$name/mix_$v/summary.json $name $v >> runs/sel/selection2.csv
done
grep "^$name," runs/sel/selection2.csv
