#!/bin/bash
# usage: select3.sh NAME CHECKPOINT CORE (fifth session): calibrate on cal32 (the paper layout,
# the general table) and on valsc48 (layout=scattered, the scattered layout's own table), then
# select2.sh's mix_lambda=0.5 runs on the four paper validation sets, then mix_lambda=0.5 on the
# movingai group's 100 held-out test instances (the cached set of paper_tables.py --groups
# movingai); one CSV line per set in runs/sel/selection2.csv.
name=$1; ck=$2; core=$3
cd "$(git rev-parse --show-toplevel)"
export OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1
mkdir -p runs/sel/$name
prefs='preferences=[0.4,0.5,0.6,0.65,0.7,0.75,0.8,0.85,0.9,0.95,1.0]'
taskset -c $core maif calibrate checkpoint=$ck instances=sets/cal32 out=runs/sel/$name/cal.pt \
  "$prefs" overwrite=true > runs/sel/$name/cal.log 2>&1
taskset -c $core maif calibrate checkpoint=runs/sel/$name/cal.pt instances=sets/valsc48 layout=scattered \
  out=runs/sel/$name/cal2.pt "$prefs" overwrite=true > runs/sel/$name/cal2.log 2>&1
benchmarks/results/issue15_retrain/select2.sh $name runs/sel/$name/cal2.pt $core calibrated
test=benchmarks/.cache/instances/L32_scattered_M10_d0.1_n100_s0
taskset -c $core maif evaluate solver=mfceq solver.checkpoint=runs/sel/$name/cal2.pt solver.mix_lambda=0.5 \
  instances=$test out=runs/sel/$name/mix_movingai100 overwrite=true progress=false > /dev/null 2>&1
python3 -c "import json,sys;s=json.load(open(sys.argv[1]));print(','.join([sys.argv[2],'movingai100','%.3f'%s['success_rate']]+[str(s.get(k)) for k in ('makespan','F_avg','MIX(0.5)')]))" \
  runs/sel/$name/mix_movingai100/summary.json $name >> runs/sel/selection2.csv
grep "^$name," runs/sel/selection2.csv
