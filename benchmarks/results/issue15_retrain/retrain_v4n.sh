#!/bin/bash
# issue 15, leg v4n (2026-12-20, ninth session, core 1): self-imitation at 30 agents. The fourth
# model's own snapshot (v4h 01:52, results/issue15_retrain/v4h_200152.pt, uncalibrated) on v4h's
# level and recipe (retrain_v4h.sh), demo.ratio 0.5, with the 30-agent (and 64x64 / 20)
# demonstrations taken from the pure policies themselves, several Boltzmann seeds each, so that
# every demonstrated action is one the student's own inputs produced (v4j's shielded plans were
# not: leg v4j got worse). Sets as for v4j (retrain_v4j.sh), sources:
#   maif demonstrate instances=sets/tS_mM out=demos/selfS_mM \
#     solvers="mfceq(preference=0.6,seed=0),mfceq(preference=0.6,seed=1),mfceq(preference=0.6,seed=2),mfceq(preference=0.65,seed=3),mfceq(preference=0.9,seed=4),mfceq(preference=0.9,seed=5),mfceq(checkpoint=runs/third.pt,preference=0.65,seed=6),mfceq(checkpoint=runs/third.pt,preference=0.9,seed=7)" \
#     'preferences=[0.65,0.9]' experiment=default copies=each
# (the fourth model packaged; runs/third.pt = `git show 22bbc83:src/maif/checkpoints/mfceq.pt`)
cd "$(git rev-parse --show-toplevel)"
D=demos
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c ${CORE:-1} maif train experiment=default out_dir=runs/v4n \
  init_from=benchmarks/results/issue15_retrain/v4h_200152.pt seed=51 progress=false env.num_envs=64 \
  'curriculum.levels=[{map_size:[32,48,64],num_agents:[10,20,30],layout:[paper,scattered]}]' \
  loss.homotopy_updates=1 loss.homotopy_end=0.99 exploration.eps_init=0.2 env.preference_low=0.5 \
  "demo.dataset=[$D/teach32_m10,$D/teach32_m20,$D/teach48_m20,$D/self32_m30,$D/self32_m30b,$D/self48_m30,$D/self64_m30,$D/self64_m20]" demo.ratio=0.5 \
  eval.beta=50 eval.preference=0.9 collector.total_frames=8000000 checkpoint_every=10
