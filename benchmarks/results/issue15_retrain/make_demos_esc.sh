#!/bin/bash
# issue 15, thirteenth session, legs v4v / v4w (CORE=N make_demos_esc.sh; 2 minutes): the
# 30-agent and 48x48 / 20 teach sets demonstrated by the third model's pure plans (as leg v4h's)
# and the fourth model's plans with the stall escape (solver.escape=3, beta 2), the stall counters
# stored (model.still_steps=8); each instance keeps the plan of the largest omega^T G at each
# preference (successful plans only)
cd "$(git rev-parse --show-toplevel)"
export OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1
T=runs/third.pt; S=src/maif/checkpoints/mfceq.pt
for spec in "32 30" "48 20" "64 30"; do
  set -- $spec
  taskset -c ${CORE:-1} maif demonstrate instances=sets/t$1_m$2 out=demos/esc_teach$1_m$2 \
    solvers="mfceq(checkpoint=$T,preference=0.65),mfceq(checkpoint=$T,preference=0.9),mfceq(checkpoint=$S,preference=0.6,escape=3),mfceq(checkpoint=$S,preference=0.9,escape=3)" \
    'preferences=[0.65,0.9]' experiment=default model.still_steps=8 copies=each progress=false
  date
done
