#!/bin/bash
# (init_from: the first shipped model, git show c80b755:src/maif/checkpoints/mfceq.pt > runs/mfceq_v1.pt)
# issue 15 retrain, leg A (2026-12-18, 07:25): fine-tune of the shipped model with the recipe
# that improved it in the ablation's control row (eps 0.1 from the start, the shipped preset
# otherwise), over the target settings; curriculum judged on the solver's Boltzmann policy at
# network lam 0.8 (the shipped calibration's choice for MIX(0.5)), 16/16 needed to promote
cd "$(git rev-parse --show-toplevel)"
OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 exec taskset -c 0 maif train experiment=default env.num_envs=16 out_dir=runs/v2 \
  init_from=runs/mfceq_v1.pt seed=1 progress=false \
  'curriculum.levels=[{map_size:32,num_agents:10},{map_size:32,num_agents:20},{map_size:48,num_agents:16},{map_size:32,num_agents:30},{map_size:64,num_agents:30}]' \
  curriculum.threshold=0.95 exploration.eps_init=0.1 loss.homotopy_updates=1 \
  eval.beta=50 eval.preference=0.8 collector.total_frames=8000000 checkpoint_every=10
