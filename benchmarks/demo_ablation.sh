#!/usr/bin/env bash
# Demonstration ablation (issue 12): 16x16, f = 4, 4 agents; demo.ratio = 0 (no demonstrations)
# vs 0.25 after the same number of updates, 3 seeds each, on one core; then greedy success and
# MIX(0.5) (means over solved instances) on 32 held-out instances at lam = 0.5.
#
#   bash benchmarks/demo_ablation.sh OUT_DIR [FRAMES] [SEEDS]
#
# FRAMES (default 8192) at 256 frames per batch and 8 updates per batch = 256 updates per run.
set -euo pipefail
OUT=${1:?usage: demo_ablation.sh OUT_DIR [FRAMES] [SEEDS]}
FRAMES=${2:-8192}
SEEDS=${3:-"0 1 2"}
export OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1
MAIF="taskset -c 1 python3 -m maif.cli"
mkdir -p "$OUT"
[ -d "$OUT/demo_inst" ] || $MAIF generate --map-size 16 --formation-size 4 --agents 4 --num 100 \
    --seed 100 --out "$OUT/demo_inst"
[ -d "$OUT/test_inst" ] || $MAIF generate --map-size 16 --formation-size 4 --agents 4 --num 32 \
    --seed 200 --out "$OUT/test_inst"
[ -d "$OUT/demos" ] || $MAIF demonstrate instances="$OUT/demo_inst" out="$OUT/demos" \
    solvers=swarm,spp experiment=smoke max_steps=64 progress=false
COMMON=(experiment=smoke env.formation_size=4 env.max_steps=64 env.num_envs=8
    "curriculum.levels=[{map_size:16,num_agents:4}]" collector.total_frames="$FRAMES"
    collector.frames_per_batch=256 collector.init_random_frames=256 optim.updates_per_batch=8
    eval.every=0 checkpoint_every=0 progress=false logger.backend=none)
for seed in $SEEDS; do
    for ratio in 0 0.25; do
        run="$OUT/r${ratio}_s${seed}"
        extra=()
        [ "$ratio" != 0 ] && extra=(demo.dataset="$OUT/demos" demo.ratio="$ratio")
        start=$(date +%s)
        $MAIF train "${COMMON[@]}" out_dir="$run" seed="$seed" "${extra[@]}"
        echo "train $run: $(( $(date +%s) - start )) s" | tee -a "$OUT/times.txt"
        $MAIF evaluate solver=mfceq solver.checkpoint="$run/checkpoints/last.pt" \
            solver.preference=0.5 solver.max_steps=64 instances="$OUT/test_inst" \
            out="$run/eval" progress=false
    done
done
python3 - "$OUT" <<'EOF'
import json, pathlib, sys
out = pathlib.Path(sys.argv[1])
print("| demo.ratio | seed | greedy success | MIX(0.5) (solved) | makespan | F_avg |")
print("|---|---|---|---|---|---|")
for run in sorted(out.glob("r*_s*")):
    s = json.loads((run / "eval" / "summary.json").read_text())
    ratio, seed = run.name[1:].split("_s")
    f = lambda k: f"{s[k]:.2f}" if isinstance(s.get(k), (int, float)) else "-"
    print(f"| {ratio} | {seed} | {s['success_rate']:.2f} | {f('MIX(0.5)')} | {f('makespan')} | {f('F_avg')} |")
EOF
