#!/bin/bash
# issue 15, nineteenth session: the full paper tables with the candidate (v5o's last checkpoint,
# calibrated by calibrate_v5o.sh) copied over src/maif/checkpoints/mfceq.pt in the working tree
# (cp runs/s19/v5o_cal2.pt src/maif/checkpoints/mfceq.pt; restored by git checkout afterwards)
cd "$(git rev-parse --show-toplevel)"
export OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1
P0="taskset -c 0 python3 benchmarks/paper_tables.py --workers 1 --out benchmarks/results/full"
P1="taskset -c 1 python3 benchmarks/paper_tables.py --workers 1 --out benchmarks/results/full"
( echo "== t123 $(date +%T)"; $P0 --groups table1,table2,table3 --json benchmarks/results/full/raw_t123.json; echo "== t123 done $(date +%T)" ) > runs/s19/full19_a.log 2>&1 &
( echo "== t4m $(date +%T)"; $P1 --groups table4,movingai --json benchmarks/results/full/raw_t4m.json
  echo "== f4l $(date +%T)"; $P1 --groups fig4_large --json benchmarks/results/full/raw_f4l.json
  echo "== f4s $(date +%T)"; $P1 --groups fig4_small --jsa-num 50 --json benchmarks/results/full/raw_f4s.json
  echo "== done $(date +%T)" ) > runs/s19/full19_b.log 2>&1 &
wait
