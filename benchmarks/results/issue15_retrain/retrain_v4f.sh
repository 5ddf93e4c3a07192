#!/bin/bash
# issue 15, leg v4f (2026-12-19, seventh session, core 0): v4b's last checkpoint (655 k frames on the
# team-size level; best scattered so far, below the shipped model on 20 / 30 agents) with v4b's
# recipe plus demonstrations of the paper layout at every team size of the level: 32x32 with 10 /
# 20 / 30 agents (seed 7000; 100 / 80 / 60 instances), sources the shipped model (network lam 0.65
# and 0.97) and SWARM (w 1.0), labelled by DESIGN §2's rule over lam 0.5 ... 1.0:
#   maif generate map_size=32 formation_size=9 agents=M num=N seed=7000 out=sets/t32_mM
#   maif demonstrate instances=sets/t32_mM out=demos/t32_mM \
#     solvers="mfceq(mix_lambda=0.5),mfceq(preference=0.97),swarm(w=1.0)" \
#     'preferences=[0.5,0.6,0.7,0.8,0.9,1.0]' experiment=default copies=once
# v4f: the same, but the demonstrations are the shipped model's own plans only (a teacher:
# distillation of its paper behaviour by the margin loss), network lam 0.65 and 0.9:
#   maif demonstrate instances=sets/t32_mM out=demos/teach32_mM \
#     solvers="mfceq(preference=0.65),mfceq(preference=0.9)" 'preferences=[0.65,0.9]' \
#     experiment=default copies=each
# The demonstrations anchor the paper layout while the collectors keep rehearsing both layouts.
cd "$(git rev-parse --show-toplevel)"
D=demos
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c ${CORE:-0} maif train experiment=default out_dir=runs/v4f \
  init_from=benchmarks/results/issue15_retrain/v4b_last.pt seed=43 progress=false env.num_envs=64 \
  'curriculum.levels=[{map_size:32,num_agents:[10,20,30],layout:[paper,scattered]}]' \
  loss.homotopy_updates=1 loss.homotopy_end=0.99 exploration.eps_init=0.2 env.preference_low=0.5 \
  "demo.dataset=[$D/teach32_m10,$D/teach32_m20,$D/teach32_m30]" demo.ratio=0.25 \
  eval.beta=50 eval.preference=0.9 collector.total_frames=8000000 checkpoint_every=10
