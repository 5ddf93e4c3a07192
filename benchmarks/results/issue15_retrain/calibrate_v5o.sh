#!/bin/bash
# issue 15, nineteenth session: the fifth model's calibration (select3.sh's two maif calibrate
# commands) on leg v5o's last checkpoint -> runs/s19/v5o_cal2.pt (= v5o_last_cal.pt)
cd "$(git rev-parse --show-toplevel)"
export OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1
mkdir -p runs/s19
prefs='preferences=[0.4,0.5,0.6,0.65,0.7,0.75,0.8,0.85,0.9,0.95,1.0]'
taskset -c 0 maif calibrate checkpoint=runs/v5o/checkpoints/last.pt instances=sets/cal32 out=runs/s19/v5o_cal.pt "$prefs" overwrite=true
taskset -c 0 maif calibrate checkpoint=runs/s19/v5o_cal.pt instances=sets/valsc48 layout=scattered out=runs/s19/v5o_cal2.pt "$prefs" overwrite=true
echo done $(date +%T)
