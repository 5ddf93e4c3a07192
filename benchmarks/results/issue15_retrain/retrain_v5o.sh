#!/bin/bash
# issue 15, leg v5o (2026-12-25, nineteenth session, core ${CORE:-0}): the 30-agent episodes
# start where the policy jams. Leg v5m's recipe (the fifth model before calibration,
# v5d_2255.pt, its Adam moments, optim.lr=1e-4, loss.target_tau=0.0005, lam in [0.1, 1]) with
# half of the 30-agent team's instances drawn from the jam sets (curriculum level field
# instances / instances_share; maif.envs.InstancePool): the positions at the onset of the final
# stall (and 16 steps before it) in the fifth model's failed rollouts on 1,200 new 30-agent
# instances (jam_starts.py, seeds 2501-2503; the sets are rebuilt by jam_sets.sh).
# Leg v5p: the same with every 30-agent instance a jam start (CORE=1 SHARE=1.0 OUT=runs/v5p).
cd "$(git rev-parse --show-toplevel)"
D=demos
J=sets/jam
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c ${CORE:-0} maif train experiment=default out_dir=${OUT:-runs/v5o} \
  init_from=benchmarks/results/issue15_retrain/v5d_2255.pt init_optimizer=true seed=73 optim.lr=1e-4 progress=false env.num_envs=64 \
  "curriculum.levels=[{map_size:[32,48,64],num_agents:[10,20,30],layout:[paper,scattered],instances:[$J/L32_M30,$J/L48_M30,$J/L64_M30],instances_share:${SHARE:-0.5}}]" \
  loss.homotopy_updates=1 loss.homotopy_end=0.99 loss.target_tau=0.0005 exploration.eps_init=0.2 \
  model.still_steps=8 env.preference_low=0.1 buffer.size=30000 buffer.storage=memmap \
  "demo.dataset=[$D/still_teach32_m10,$D/still_teach32_m20,$D/esc_teach32_m30,$D/esc_teach48_m20,$D/esc_teach64_m30]" demo.ratio=0.5 \
  demo.goal_margin=0.1 demo.stall_patience=3 demo.stall_weight=50 \
  eval.beta=50 eval.preference=0.65 eval.every=60 eval.num_episodes=0 \
  'eval.instances=[sets/v32_m30,sets/v64_m30,sets/val20]' eval.best=heldout/success_rate \
  collector.total_frames=8000000 checkpoint_every=10
