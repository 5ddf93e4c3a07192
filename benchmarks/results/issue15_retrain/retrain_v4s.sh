#!/bin/bash
# issue 15, leg v4s (2026-12-24, twelfth session, core ${CORE:-0}): the stall escape as the
# behaviour policy (exploration.escape=3, exploration.escape_beta=2: maif.modules.EscapeExploration
# with maif.envs.StillCounter): each collected step, every agent off its goal that has not moved for
# 3 steps, and every agent on its goal 4-adjacent to one, draws from softmax(2 omega^T Q), the
# execution rule that lifts the 30-agent success (benchmarks/README "Execution-time stall escape").
# Unlike exploration.yield_prob (leg v4q: a random step aside next to *any* agent off its goal) it
# acts only in a real stall. From leg v4q's last checkpoint (v4q_last.pt: 968 k frames with the yield lever), so the yield lever is replaced by the escape;
# v4q's level, recipe and demonstrations otherwise (retrain_v4q.sh; the demonstration sets
# regenerated with the third model as in retrain_v4f.sh / retrain_v4h.sh, same row counts).
cd "$(git rev-parse --show-toplevel)"
D=demos
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c ${CORE:-0} maif train experiment=default out_dir=runs/v4s \
  init_from=benchmarks/results/issue15_retrain/v4q_last.pt seed=56 progress=false env.num_envs=64 \
  'curriculum.levels=[{map_size:[32,48,64],num_agents:[10,20,30],layout:[paper,scattered]}]' \
  loss.homotopy_updates=1 loss.homotopy_end=0.99 exploration.eps_init=0.2 exploration.escape=3 exploration.escape_beta=2 \
  env.preference_low=0.5 buffer.size=30000 \
  "demo.dataset=[$D/teach32_m10,$D/teach32_m20,$D/teach32_m30,$D/teach48_m20,$D/teach64_m30]" demo.ratio=0.5 \
  eval.beta=50 eval.preference=0.9 collector.total_frames=8000000 checkpoint_every=10
