#!/bin/bash
# (init_from: the first shipped model, git show c80b755:src/maif/checkpoints/mfceq.pt > runs/mfceq_v1.pt)
# issue 15 retrain, leg 1 (2026-12-18): fine-tune of the shipped model, core 0
cd "$(git rev-parse --show-toplevel)"
D=demos  # maif demonstrate sets, see benchmarks/README.md
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c 0 maif train experiment=default env.num_envs=16 out_dir=runs/v2 \
  init_from=runs/mfceq_v1.pt seed=1 progress=false \
  'curriculum.levels=[{map_size:32,num_agents:10},{map_size:32,num_agents:20},{map_size:48,num_agents:16},{map_size:32,num_agents:30},{map_size:64,num_agents:30}]' \
  env.shaping=0.5 exploration.eps_init=0.1 \
  loss.homotopy_end=0.5 loss.homotopy_updates=1 \
  "demo.dataset=[$D/d32_m10,$D/d32_m20,$D/d48_m16,$D/d32_m30]" demo.ratio=0.25 demo.ratio_end=0.05 demo.decay_updates=30000 \
  collector.total_frames=8000000 checkpoint_every=10
