#!/bin/bash
# usage: table2_check.sh NAME CALIBRATED_CKPT CORE (seventh session): the checkpoint (already
# calibrated by select3.sh: runs/sel/NAME/cal2.pt) with solver.mix_lambda=0.5 on paper_tables.py's
# 100-instance sets (seed 0) of Table II's 32x32 / 10, 20, 30, 48x48 / 20, 64x64 / 30 and of
# 48x48 / 16 (Table III's M = 16); one CSV line per set in runs/sel/table2.csv
# (name, set, success, makespan, F_avg, MIX(0.5)).
name=$1; ck=$2; core=$3
cd "$(git rev-parse --show-toplevel)"
export OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1
mkdir -p runs/sel/$name
for s in L32_f9_M10 L32_f9_M20 L32_f9_M30 L48_f9_M20 L64_f9_M30 L48_f9_M16; do
  taskset -c $core maif evaluate solver=mfceq solver.checkpoint=$ck solver.mix_lambda=0.5 \
    instances=benchmarks/.cache/instances/${s}_d0.1_n100_s0 out=runs/sel/$name/t2_$s overwrite=true progress=false > /dev/null 2>&1
  python3 -c "import json,sys;s=json.load(open(sys.argv[1]));print(','.join([sys.argv[2],sys.argv[3],'%.3f'%s['success_rate']]+[str(s.get(k)) for k in ('makespan','F_avg','MIX(0.5)')]))" \
    runs/sel/$name/t2_$s/summary.json $name $s >> runs/sel/table2.csv
done
grep "^$name," runs/sel/table2.csv
