#!/bin/bash
# issue 15, leg v2hy (2026-12-18, third session, core 1): v2h continued from its 13:29 snapshot
# (343 k frames, 5,312 updates; copied to runs/v2hy/checkpoints/last.pt) with
# exploration.yield_prob=0.1 added (finished agents next to a stuck agent step aside), everything
# else (optimizer, schedules, curriculum level, buffer policy) resumed as v2h had it.
cd "$(git rev-parse --show-toplevel)"
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c 1 maif train resume=runs/v2hy out_dir=runs/v2hy \
  exploration.yield_prob=0.1 progress=false
