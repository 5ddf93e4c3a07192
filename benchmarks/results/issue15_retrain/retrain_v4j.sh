#!/bin/bash
# issue 15, leg v4j (2026-12-20, ninth session, core 0): v4h's last checkpoint (682 k frames; the
# fourth model is its 01:52 snapshot) on v4h's level, with a stronger teacher on the team sizes it
# loses: on the 30-agent maps (and 64x64 / 20) the demonstrations are the best plan, by DESIGN §2's
# rule, of six sources — the fourth model (this repository's checkpoint) at lam 0.65 / 0.9, pure and
# through the CS-PIBT shield, and the third model (`git show 22bbc83:src/maif/checkpoints/mfceq.pt`,
# copied to runs/third.pt) shielded at lam 0.65 / 0.9 — beside v4h's teacher sets at 10 / 20 agents:
#   maif generate map_size=32 formation_size=9 agents=30 num=100 seed=7100 out=sets/t32_m30b
#   maif generate map_size=48 formation_size=9 agents=30 num=100 seed=7000 out=sets/t48_m30
#   maif generate map_size=64 formation_size=9 agents=20 num=80 seed=7000 out=sets/t64_m20
#   (sets/t32_m30, sets/t64_m30: retrain_v4f.sh, retrain_v4h.sh)
#   maif demonstrate instances=sets/tS_mM out=demos/shieldS_mM \
#     solvers="mfceq(preference=0.65),mfceq(preference=0.9),mfceq(preference=0.65,shield=pibt),mfceq(preference=0.9,shield=pibt),mfceq(checkpoint=runs/third.pt,preference=0.65,shield=pibt),mfceq(checkpoint=runs/third.pt,preference=0.9,shield=pibt)" \
#     'preferences=[0.65,0.9]' experiment=default copies=each
# (run with the fourth model packaged, before any later model replaced it)
cd "$(git rev-parse --show-toplevel)"
D=demos
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c ${CORE:-0} maif train experiment=default out_dir=runs/v4j \
  init_from=benchmarks/results/issue15_retrain/v4h_last.pt seed=49 progress=false env.num_envs=64 \
  'curriculum.levels=[{map_size:[32,48,64],num_agents:[10,20,30],layout:[paper,scattered]}]' \
  loss.homotopy_updates=1 loss.homotopy_end=0.99 exploration.eps_init=0.2 env.preference_low=0.5 \
  "demo.dataset=[$D/teach32_m10,$D/teach32_m20,$D/teach48_m20,$D/shield32_m30,$D/shield32_m30b,$D/shield48_m30,$D/shield64_m30,$D/shield64_m20]" demo.ratio=0.5 \
  eval.beta=50 eval.preference=0.9 collector.total_frames=8000000 checkpoint_every=10
