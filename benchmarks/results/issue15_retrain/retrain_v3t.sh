#!/bin/bash
# issue 15, leg v3t (2026-12-18, fourth session, core 0): the third shipped model fine-tuned on
# SCATTERED instances (layout=scattered: MovingAI-style starts and goals, F(0) > 0), with v2h's
# recipe (loss.homotopy_end=0.99, the first fine-tune that did not drift). The shipped model puts
# 9 % of the agents of valsc on their goals at lam 0.8 and 2 % at lam 1.0 (never trained on the
# layout). On scattered instances F^i is ~20 per agent (paper layout: 0-3), so lam is kept in
# [0.9, 1) where the path cost and the progress bonus still weigh against the formation term.
# Then mixed levels (paper + scattered in every batch) so that the paper layout is rehearsed.
# v3t = v3s (paired, next seed) with one change: lam in [0.98, 1) (evaluated at 0.99), where the
# path cost outweighs 0.02 F^i ~ 0.4: does the formation term's weight stop the team short of
# its goals (v3s at 256 k frames: agents stall ~8 cells off their goals)?
cd "$(git rev-parse --show-toplevel)"
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c 0 maif train experiment=default out_dir=runs/v3t \
  init_from=src/maif/checkpoints/mfceq.pt seed=12 progress=false env.num_envs=64 \
  'curriculum.levels=[{map_size:32,num_agents:10,layout:scattered},{map_size:32,num_agents:10,layout:[paper,scattered]},{map_size:32,num_agents:20,layout:[paper,scattered]}]' \
  curriculum.threshold=0.8 loss.homotopy_updates=1 loss.homotopy_end=0.99 \
  exploration.eps_init=0.5 env.preference_low=0.98 \
  eval.beta=50 eval.preference=0.99 collector.total_frames=8000000 checkpoint_every=10
