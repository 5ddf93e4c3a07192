#!/bin/bash
# issue 15, fifteenth session (CORE=N escape_probe15.sh; ~12 s a run): the stall escape's patience
# (solver.escape) and beta (solver.escape_beta), alone and with the CS-PIBT shield, for the fifth
# model on the two validation sets the escape's 3 / 2 were chosen on with the fourth model
# (50 instances each of 32x32 and 64x64 with 30 agents, seed 8000), and the fourth model's rows
# (runs/fourth.pt: git show 6d6cf0a:src/maif/checkpoints/mfceq.pt); one line per run:
# NAME success MIX(0.5). Output: escape_probe15.txt (stopped after the fourth model's 3 / 2 rows).
cd "$(git rev-parse --show-toplevel)"
[ -f runs/fourth.pt ] || git show 6d6cf0a:src/maif/checkpoints/mfceq.pt > runs/fourth.pt
export OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1
C="taskset -c ${CORE:-0}"
for m in 32 64; do [ -d sets/v${m}_m30 ] || $C maif generate map_size=$m formation_size=9 agents=30 num=50 seed=8000 out=sets/v${m}_m30; done
for ck in fifth:src/maif/checkpoints/mfceq.pt fourth:runs/fourth.pt; do
 for eb in 3:2 3:5 5:2 5:5 8:2; do e=${eb%%:*}; b=${eb##*:}
  for sh in null pibt; do for m in 32 64; do
   o=runs/escp/${ck%%:*}_e${e}_b${b}_${sh}_$m
   $C maif evaluate solver=mfceq solver.checkpoint=${ck#*:} solver.mix_lambda=0.5 solver.escape=$e solver.escape_beta=$b solver.shield=$sh \
     instances=sets/v${m}_m30 out=$o overwrite=true progress=false > /dev/null 2>&1
   python3 -c "import json,sys;s=json.load(open(sys.argv[1]+'/summary.json'));print(sys.argv[1].split('/')[-1], '%.2f'%s['success_rate'], s.get('MIX(0.5)'))" $o
  done; done
 done
done
