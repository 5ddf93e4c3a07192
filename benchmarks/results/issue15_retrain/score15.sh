#!/bin/bash
# usage: score15.sh NAME CKPT CORE: score10.sh (calibration, the validation sets, movingai100, the
# escape's two 30-agent sets), then the raw network preferences 0.1 and 0.3 on val20
name=$1; ck=$2; core=$3
cd "$(git rev-parse --show-toplevel)"
export OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1
benchmarks/results/issue15_retrain/score10.sh $name $ck $core > /dev/null
for p in 0.1 0.3; do
  taskset -c $core maif evaluate solver=mfceq solver.checkpoint=$ck solver.preference=$p \
    instances=sets/val20 out=runs/sel/$name/raw_val20_$p overwrite=true progress=false > /dev/null 2>&1
  python3 -c "import json,sys;s=json.load(open(sys.argv[1]));print(','.join([sys.argv[2],'val20_raw'+sys.argv[3],'%.3f'%s['success_rate']]+[str(s.get(k)) for k in ('makespan','F_avg','MIX(0.5)')]))" \
    runs/sel/$name/raw_val20_$p/summary.json $name $p >> runs/sel/selection2.csv
done
grep "^$name," runs/sel/selection2.csv
