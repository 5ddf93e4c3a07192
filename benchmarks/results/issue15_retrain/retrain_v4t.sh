#!/bin/bash
# issue 15, leg v4t (2026-12-24, twelfth session, core ${CORE:-1}): the stall escape as the behaviour
# policy (as leg v4r: exploration.escape=3, exploration.escape_beta=2) *and* the stall counters as a
# network input (model.still_steps=8: maif.modules.RelativePositionEncoder reads each agent's
# ("agents", "still") from maif.envs.StillCounter, saturating at 8 steps: a fourth raster channel of
# the other agents' counts and the agent's own). Without the counters the positions of a stall and of
# a team that just arrived look the same, so the escape's moves in the data cannot be told apart
# from needless ones; with them a seated agent can learn to make way only where a neighbour is stuck.
# From the shipped (fourth) model's snapshot (v4h_200152.pt); init_from adds the new input with zero
# weights (the same Q-values until trained). v4q's level, recipe and demonstrations otherwise, the
# demonstrations written with the counters:
#   maif demonstrate instances=sets/tS_mM out=demos/still_teachS_mM \
#     solvers="mfceq(checkpoint=runs/third.pt,preference=0.65),mfceq(checkpoint=runs/third.pt,preference=0.9)" \
#     'preferences=[0.65,0.9]' experiment=default model.still_steps=8 copies=each
# (runs/third.pt: git show 652238b:src/maif/checkpoints/mfceq.pt, the third model, the teacher of
# retrain_v4f.sh / retrain_v4h.sh; the same row counts as their sets.)
cd "$(git rev-parse --show-toplevel)"
D=demos
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c ${CORE:-1} maif train experiment=default out_dir=runs/v4t \
  init_from=benchmarks/results/issue15_retrain/v4h_200152.pt seed=57 progress=false env.num_envs=64 \
  'curriculum.levels=[{map_size:[32,48,64],num_agents:[10,20,30],layout:[paper,scattered]}]' \
  loss.homotopy_updates=1 loss.homotopy_end=0.99 exploration.eps_init=0.2 exploration.escape=3 exploration.escape_beta=2 \
  model.still_steps=8 env.preference_low=0.5 buffer.size=30000 \
  "demo.dataset=[$D/still_teach32_m10,$D/still_teach32_m20,$D/still_teach32_m30,$D/still_teach48_m20,$D/still_teach64_m30]" demo.ratio=0.5 \
  eval.beta=50 eval.preference=0.9 collector.total_frames=8000000 checkpoint_every=10
