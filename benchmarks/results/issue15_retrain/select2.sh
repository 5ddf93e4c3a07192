#!/bin/bash
# usage: select2.sh NAME CHECKPOINT CORE [calibrated]: calibrate on cal32 (30 instances of
# 32x32 / 10, seed 101; network lam 0.4 ... 1.0) unless the 4th argument says the checkpoint
# already carries its table, then mix_lambda=0.5 on the four validation sets; one CSV line per
# set in runs/sel/selection2.csv (name, set, success, makespan, F_avg, MIX(0.5))
name=$1; ck=$2; core=$3
cd "$(git rev-parse --show-toplevel)"
export OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1
mkdir -p runs/sel/$name
if [ "$4" != calibrated ]; then
  taskset -c $core maif calibrate checkpoint=$ck instances=sets/cal32 out=runs/sel/$name/cal.pt \
    'preferences=[0.4,0.5,0.6,0.65,0.7,0.75,0.8,0.85,0.9,0.95,1.0]' overwrite=true > runs/sel/$name/cal.log 2>&1
  ck=runs/sel/$name/cal.pt
fi
for v in val32b val20 val48 val30b; do
  taskset -c $core maif evaluate solver=mfceq solver.checkpoint=$ck solver.mix_lambda=0.5 \
    instances=sets/$v out=runs/sel/$name/mix_$v overwrite=true progress=false > /dev/null 2>&1
  python3 -c "import json,sys;s=json.load(open(sys.argv[1]));print(','.join([sys.argv[2],sys.argv[3],'%.3f'%s['success_rate']]+[str(s.get(k)) for k in ('makespan','F_avg','MIX(0.5)')]))" \
    runs/sel/$name/mix_$v/summary.json $name $v >> runs/sel/selection2.csv
done
