#!/bin/bash
# issue 15, leg v3y (2026-12-18, fifth session, core 1, 35 minutes): v3x's 19:58 snapshot (the
# best scattered checkpoint by valsc48: 0.88; movingai test 0.84) kept at ONE team size, mixed
# paper + scattered 32x32 / 10, lam in [0.5, 1): v3x's scattered success oscillated with each
# team-size promotion; does 32x32 / 10 alone let both layouts settle?
cd "$(git rev-parse --show-toplevel)"
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c 1 maif train experiment=default out_dir=runs/v3y \
  init_from=benchmarks/results/issue15_retrain/v3x_1958_cal.pt seed=19 progress=false env.num_envs=64 \
  'curriculum.levels=[{map_size:32,num_agents:10,layout:[paper,scattered]}]' \
  loss.homotopy_updates=1 loss.homotopy_end=0.99 exploration.eps_init=0.2 env.preference_low=0.5 \
  eval.beta=50 eval.preference=0.9 collector.total_frames=8000000 checkpoint_every=10
