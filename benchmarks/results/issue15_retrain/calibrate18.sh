#!/bin/bash
# issue 15, eighteenth session (core ${CORE:-1}): a calibration table for every setting the paper
# tables run solver.mix_lambda on, measured on validation sets of that setting (seeds 1801-1819;
# the tables' test sets are seed 0), chained onto the fifth model's checkpoint (its general
# 32x32 / 10 and scattered-layout tables kept). 50 instances per setting; the 16-agent settings
# (Table I and III) mix f = 7 / 9 / 11 (17 + 17 + 16 instances), since a setting's key
# (maif.trainers.calibration.instance_settings) does not carry f.
set -e
cd "$(git rev-parse --show-toplevel)"
export OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1
T="taskset -c ${CORE:-1}"
V=${VAL:-sets/cal18}
OUT=${OUT:-runs/cal18}
mkdir -p $V $OUT
gen() {  # name args...
  local name=$1; shift
  [ -d $V/$name ] || $T maif generate "$@" out=$V/$name
}
seed=1800
for L in 32 48 64; do for M in 10 20 30; do
  seed=$((seed + 1)); gen L${L}_M${M} map_size=$L formation_size=9 agents=$M num=50 seed=$seed
done; done
for L in 32 48 64; do
  seed=$((seed + 1))
  for f in 7 9 11; do n=17; [ $f = 11 ] && n=16
    gen L${L}_M16_f$f map_size=$L formation_size=$f agents=16 num=$n seed=$seed
  done
  [ -d $V/L${L}_M16 ] || $T python3 -c "
import sys, torch
from maif.data import load_instances, save_instances
parts = [load_instances(p) for p in sys.argv[2:]]
save_instances(torch.cat([p.to_tensordict() for p in parts]), sys.argv[1])" \
    $V/L${L}_M16 $V/L${L}_M16_f7 $V/L${L}_M16_f9 $V/L${L}_M16_f11
done
seed=$((seed + 1)); gen L32_M10_scattered layout=scattered map_size=32 agents=10 num=50 seed=$seed
for M in 10 15 20 25 30 35 40; do
  seed=$((seed + 1))
  gen L32_M${M}_dynamic map_size=32 formation_size=9 agents=$M num=50 seed=$seed dynamic=true switch_step=30
done
prev=src/maif/checkpoints/mfceq.pt
for name in L32_M10 L32_M20 L32_M30 L48_M10 L48_M20 L48_M30 L64_M10 L64_M20 L64_M30 \
    L32_M16 L48_M16 L64_M16 L32_M10_scattered \
    L32_M10_dynamic L32_M15_dynamic L32_M20_dynamic L32_M25_dynamic L32_M30_dynamic \
    L32_M35_dynamic L32_M40_dynamic; do
  out=$OUT/after_$name.pt
  if [ ! -f $out ]; then
    echo "== $name $(date +%T)"
    $T maif calibrate checkpoint=$prev instances=$V/$name setting=true out=$out
  fi
  prev=$out
done
cp $prev $OUT/all.pt
echo "== done $(date +%T)"
