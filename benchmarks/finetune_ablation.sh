#!/bin/bash
# Issue 15 ablation, fine-tune design: each lever alone on one base, from the shipped model
# (init_from=), 122,880 frames (1,896 updates) on 32x32 / 10, then the solver's Boltzmann policy
# (beta 50) on the same validation set at network lam 0.5 and 0.8, and one table with 95 %
# bootstrap intervals (benchmarks/ablation_table.py). One heavy job per core: run it pinned,
#   CORE=1 [INIT=CKPT] benchmarks/finetune_ablation.sh OUT_DIR VAL_SET DEMO_SET [ARM ...]
# INIT: the model every row starts from (default: the shipped one). The recorded rows
# (benchmarks/README.md) started from the first shipped model:
#   git show c80b755:src/maif/checkpoints/mfceq.pt > runs/mfceq_v1.pt; INIT=runs/mfceq_v1.pt
# VAL_SET: maif generate map_size=32 formation_size=9 agents=10 num=32 seed=202 out=VAL_SET
# DEMO_SET: maif demonstrate instances=<32x32/10 set> out=DEMO_SET experiment=default copies=once
#           solvers="swarm(w=1.0),spp(lam=0.5)" (read by the demos arms only)
# The yield and escape arms (twelfth session): the two behaviour-policy levers for stalls,
# exploration.yield_prob=0.1 and the stall escape exploration.escape=3 (EscapeExploration), and
# the escape with the stall counters as a network input (model.still_steps=8).
set -euo pipefail
out=${1:?OUT_DIR}; val=${2:?VAL_SET}; demos=${3:?DEMO_SET}; shift 3
core=${CORE:-0}
init=${INIT:-$(python3 -c 'from maif.solvers.learned import PACKAGED_CHECKPOINT as p; print(p)')}
export OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1
declare -A ARMS=(
  [control]=""
  [kappa04]="env.shaping=0.4"
  [potential]="env.shaping_kind=potential"
  [demos]="demo.dataset=$demos demo.ratio=0.25"
  [homotopy05]="loss.homotopy_end=0.5"
  [boltzmann]="exploration.kind=boltzmann exploration.beta_init=10 exploration.beta_end=50"
  [nstep3]="loss.n_step=3"
  [prefcurr]="env.preference_low=0.8 env.preference_widen_frames=122880"
  [boltz_demos]="exploration.kind=boltzmann exploration.beta_init=10 exploration.beta_end=50 demo.dataset=$demos demo.ratio=0.25"
  [yield]="exploration.yield_prob=0.1"
  [escape]="exploration.escape=3 exploration.escape_beta=2"
  [escape_still]="exploration.escape=3 exploration.escape_beta=2 model.still_steps=8"
)
order=(control kappa04 potential demos homotopy05 boltzmann nstep3 prefcurr boltz_demos yield escape escape_still)
arms=("${@:-${order[@]}}")
evaluate() {  # evaluate NAME CHECKPOINT
  for p in 0.5 0.8; do
    taskset -c "$core" maif evaluate solver=mfceq solver.checkpoint="$2" solver.preference=$p \
      instances="$val" out="$out/$1/eval_p$p" overwrite=true progress=false
  done
}
mkdir -p "$out"
evaluate shipped "$init"
for arm in "${arms[@]}"; do
  # shellcheck disable=SC2086  # the overrides are meant to split into words
  taskset -c "$core" maif train experiment=default env.num_envs=16 out_dir="$out/$arm" overwrite=true seed=0 \
    progress=false init_from="$init" \
    'curriculum.levels=[{map_size:32,num_agents:10}]' exploration.eps_init=0.1 \
    loss.homotopy_updates=1 eval.every=0 checkpoint_every=100 collector.total_frames=122880 \
    ${ARMS[$arm]} > "$out/$arm.log" 2>&1
  evaluate "$arm" "$out/$arm"
done
rows=(shipped=$out/shipped)
for arm in "${arms[@]}"; do rows+=("$arm=$out/$arm"); done
python3 "$(dirname "$0")/ablation_table.py" "${rows[@]}" --out "$out/table.md"
