#!/bin/bash
# issue 15, leg v4w (2026-12-24, thirteenth session, core ${CORE:-1}): the stall escape taught by
# demonstration, to a network that sees the stall counters. Legs v4r / v4t put the escape into the
# behaviour policy, where Q-learning must find that making way pays from a small TD gap (waiting
# one more step costs only a step of delay); here the demonstration margin loss shows it outright.
# The 30-agent and 48x48 / 20 teach sets are demonstrated by the third model's pure plans (as
# v4h's) *and* the fourth model's plans with the execution-time escape (solver.escape=3), the
# counters stored (runs/make_demos_esc.sh, committed beside this script as make_demos_esc.sh):
#   maif demonstrate instances=sets/tS_mM out=demos/esc_teachS_mM \
#     solvers="mfceq(checkpoint=runs/third.pt,preference=0.65),mfceq(checkpoint=runs/third.pt,preference=0.9),mfceq(checkpoint=src/maif/checkpoints/mfceq.pt,preference=0.6,escape=3),mfceq(checkpoint=src/maif/checkpoints/mfceq.pt,preference=0.9,escape=3)" \
#     'preferences=[0.65,0.9]' experiment=default model.still_steps=8 copies=each
# Each instance keeps the plan of the largest omega^T G at each preference, so the escape's plans
# are the demonstrations where the pure plans stall. The escape's choice is a function of the
# counters the network reads (an agent's own and its neighbours'), unlike the shield's (v4j), which
# acts on the other agents' intended moves. Leg v4v's demonstrations from leg v4t's last
# checkpoint, with v4t's escape in the behaviour policy (exploration.escape=3, beta 2) as well:
# v4t's recipe with the escape's demonstrations.
cd "$(git rev-parse --show-toplevel)"
D=demos
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c ${CORE:-1} maif train experiment=default out_dir=runs/v4w \
  init_from=benchmarks/results/issue15_retrain/v4t_last.pt seed=60 progress=false env.num_envs=64 \
  'curriculum.levels=[{map_size:[32,48,64],num_agents:[10,20,30],layout:[paper,scattered]}]' \
  loss.homotopy_updates=1 loss.homotopy_end=0.99 exploration.eps_init=0.2 exploration.escape=3 exploration.escape_beta=2 \
  model.still_steps=8 env.preference_low=0.5 buffer.size=30000 \
  "demo.dataset=[$D/still_teach32_m10,$D/still_teach32_m20,$D/esc_teach32_m30,$D/esc_teach48_m20,$D/esc_teach64_m30]" demo.ratio=0.5 \
  eval.beta=50 eval.preference=0.9 collector.total_frames=8000000 checkpoint_every=10
