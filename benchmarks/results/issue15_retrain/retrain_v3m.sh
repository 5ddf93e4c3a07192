#!/bin/bash
# issue 15 retrain, candidate v3m (2026-12-18 session 2, 10:55, core 0): the shipped second model
# (v2d 235 k snapshot; runs/shipped_v2.pt = git show 6767cdb:src/maif/checkpoints/mfceq.pt)
# fine-tuned at lr 1e-4 on MIXED levels (LevelConfig lists, maif.envs.InstanceMixture): every
# batch mixes the paper layout with scattered starts and goals, a quarter of them dynamic
# formations (switch at t = 30); 32x32 with 10 then 20 agents, then 32x32 / 40 (half dynamic)
cd "$(git rev-parse --show-toplevel)"
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c 0 maif train experiment=default env.num_envs=16 out_dir=runs/v3m \
  init_from=runs/shipped_v2.pt seed=7 optim.lr=1e-4 progress=false \
  'curriculum.levels=[{map_size:32,num_agents:10,layout:[paper,scattered],dynamic:0.25},{map_size:32,num_agents:20,layout:[paper,scattered],dynamic:0.25},{map_size:32,num_agents:40,dynamic:0.5}]' \
  curriculum.threshold=0.85 loss.homotopy_updates=1 exploration.eps_init=0.1 \
  eval.beta=50 eval.preference=0.8 collector.total_frames=8000000 checkpoint_every=10
