#!/bin/bash
# issue 15, eighteenth session (core ${CORE:-1}), after calibrate18.sh: the 50-instance tables of
# the static settings were noisy (their choices moved Table II's rows both ways), so each static
# setting is measured again on 100 more validation instances (seeds 1901-1913) and the two
# tables are pooled (PreferenceCalibration.pooled: exact means over all 150 instances); the
# dynamic settings keep their 50-instance tables.
set -e
cd "$(git rev-parse --show-toplevel)"
export OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1
T="taskset -c ${CORE:-1}"
V=${VAL:-sets/cal18b}
OUT=${OUT:-runs/cal18b}
mkdir -p $V $OUT
gen() {  # name args...
  local name=$1; shift
  [ -d $V/$name ] || $T maif generate "$@" out=$V/$name
}
seed=1900
for L in 32 48 64; do for M in 10 20 30; do
  seed=$((seed + 1)); gen L${L}_M${M} map_size=$L formation_size=9 agents=$M num=100 seed=$seed
done; done
for L in 32 48 64; do
  seed=$((seed + 1))
  for f in 7 9 11; do n=33; [ $f = 7 ] && n=34
    gen L${L}_M16_f$f map_size=$L formation_size=$f agents=16 num=$n seed=$seed
  done
  [ -d $V/L${L}_M16 ] || $T python3 -c "
import sys, torch
from maif.data import load_instances, save_instances
parts = [load_instances(p) for p in sys.argv[2:]]
save_instances(torch.cat([p.to_tensordict() for p in parts]), sys.argv[1])" \
    $V/L${L}_M16 $V/L${L}_M16_f7 $V/L${L}_M16_f9 $V/L${L}_M16_f11
done
seed=$((seed + 1)); gen L32_M10_scattered layout=scattered map_size=32 agents=10 num=100 seed=$seed
prev=runs/cal18/all.pt
for name in L32_M10 L32_M20 L32_M30 L48_M10 L48_M20 L48_M30 L64_M10 L64_M20 L64_M30 \
    L32_M16 L48_M16 L64_M16 L32_M10_scattered; do
  out=$OUT/after_$name.pt
  if [ ! -f $out ]; then
    echo "== $name $(date +%T)"
    $T maif calibrate checkpoint=$prev instances=$V/$name setting=true out=$out
  fi
  prev=$out
done
# pool each new table with the 50-instance one of calibrate18.sh
$T python3 - runs/cal18/all.pt $prev $OUT/all.pt <<'PY'
import sys
from maif.trainers.calibration import SETTING_TABLES_KEY, PreferenceCalibration
from maif.trainers.checkpoint import read_checkpoint, write_checkpoint
old, new = read_checkpoint(sys.argv[1]), read_checkpoint(sys.argv[2])
tables = dict(new[SETTING_TABLES_KEY])
for key, table in old[SETTING_TABLES_KEY].items():
    if tables[key] != table:  # remeasured: pool the two
        pooled = PreferenceCalibration.from_dict(tables[key]).pooled(PreferenceCalibration.from_dict(table))
        tables[key] = pooled.to_dict()
        print(key, {mu: pooled.network_preference(mu) for mu in (0.1, 0.3, 0.5, 0.7, 0.9)})
new[SETTING_TABLES_KEY] = tables
new.pop("maif_checkpoint", None)
write_checkpoint(new, sys.argv[3])
PY
echo "== done $(date +%T)"
