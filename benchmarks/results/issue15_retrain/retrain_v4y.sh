#!/bin/bash
# issue 15, leg v4y (2026-12-24, thirteenth session, core ${CORE:-0}): leg v4v with the margin's
# stall rule (demo.stall_patience=3 demo.stall_weight=50; DemonstrationMarginLoss(stall=)). In the
# escape's plans a seated agent next to a stuck one moves in only 18 % of its steps (it draws from
# softmax(2 omega^T Q), where its wait scores highest), so v4v's plain margin mostly teaches a wait
# in a stall (measured on demos/esc_teach32_m30: 0.68 % of the agent-steps are seated next to a
# stuck agent, 0.77 % stuck). With the rule, the waits of agents in a stall (the escape's rule
# read from the rows: off the goal and still for 3 steps, or seated next to such an agent) count
# 0 in the margin and their moves count 5 times. Everything else as retrain_v4v.sh.
# v4y: leg v4x with demo.stall_weight=50. After 435 k frames of v4x (weight 5) its greedy policy
# still waits beside a stuck agent as often as elsewhere (stall_greedy_probe.py on
# runs/probe_esc_v32: wait gap 0.855 beside a stuck agent, 0.879 elsewhere, moves 0.001), and
# the margin term is a small part of the update (loss_demo 0.4-3.4 against the envelope loss's
# 20-70), so the stall moves get ten times the weight.
cd "$(git rev-parse --show-toplevel)"
D=demos
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c ${CORE:-0} maif train experiment=default out_dir=runs/v4y \
  init_from=benchmarks/results/issue15_retrain/v4u_last.pt seed=62 progress=false env.num_envs=64 \
  'curriculum.levels=[{map_size:[32,48,64],num_agents:[10,20,30],layout:[paper,scattered]}]' \
  loss.homotopy_updates=1 loss.homotopy_end=0.99 exploration.eps_init=0.2 \
  model.still_steps=8 env.preference_low=0.5 buffer.size=30000 \
  "demo.dataset=[$D/still_teach32_m10,$D/still_teach32_m20,$D/esc_teach32_m30,$D/esc_teach48_m20,$D/esc_teach64_m30]" demo.ratio=0.5 \
  demo.stall_patience=3 demo.stall_weight=50 \
  eval.beta=50 eval.preference=0.9 collector.total_frames=8000000 checkpoint_every=10
