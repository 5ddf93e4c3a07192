"""MFC-EQ built by hand from maif's modules: the loop MFCEQTrainer runs, in ~60 lines.

python examples/train_by_hand.py --frames 20000
"""

from __future__ import annotations

import argparse
import logging

import torch
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import TransformedEnv
from torchrl.objectives import SoftUpdate

from maif.envs import InstanceGenerator, MAiFEnv, PreferenceTransform
from maif.modules import make_mfq_policy, make_mfq_value_network
from maif.objectives import EnvelopeMeanFieldLoss, HomotopySchedule

p = argparse.ArgumentParser()
p.add_argument("--frames", type=int, default=20_000)
p.add_argument("--warmup", type=int, default=512, help="transitions before the first update")
p.add_argument("--seed", type=int, default=0)
args = p.parse_args()
logging.basicConfig(level=logging.INFO)
torch.manual_seed(args.seed)

# environment: sampled 16x16 instances, 4 agents in a 4x4 formation, lam ~ U[0, 1) per episode
gen = InstanceGenerator(map_size=16, formation_size=4, num_agents=4, seed=args.seed)
env = TransformedEnv(
    MAiFEnv(generator=gen, batch_size=[8], max_steps=64), PreferenceTransform(seed=args.seed)
)

# learner: shared Q-network, Boltzmann policy, envelope loss with its target network
value_net = make_mfq_value_network()
policy = make_mfq_policy(
    value_net,
    exploration="boltzmann",
    beta_init=1.0,
    beta_end=10.0,
    annealing_num_steps=args.frames,
)
loss = EnvelopeMeanFieldLoss(value_net, num_preferences=4)
loss.make_value_estimator(gamma=0.95)
target = SoftUpdate(loss, tau=0.01)
homotopy = HomotopySchedule(loss, num_steps=args.frames // 16)
optim = torch.optim.Adam(loss.value_network_params.values(True, True), lr=3e-4)

collector = Collector(
    env,
    policy,
    frames_per_batch=128,
    total_frames=args.frames,
    auto_register_policy_transforms=False,
)
buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(20_000), batch_size=32)

for i, batch in enumerate(collector):
    buffer.extend(batch.reshape(-1).select(*loss.in_keys, strict=False))
    if len(buffer) < args.warmup:
        continue
    for _ in range(4):
        out = loss(buffer.sample())
        (out["loss_a"] + out["loss_b"]).backward()
        torch.nn.utils.clip_grad_norm_(loss.value_network_params.values(True, True), 10.0)
        optim.step()
        optim.zero_grad()
        target.step()
        homotopy.step()
    policy.module[-1].step(batch.numel())  # anneal beta
    done = batch["next", "done"]
    success = batch["next", "terminated"][done].float().mean().item() if done.any() else 0.0
    logging.info(
        "iter %d  frames %d  L_A %.3f  L_B %.3f  zeta %.2f  success %.2f",
        i,
        (i + 1) * batch.numel(),
        out["l_a"],
        out["l_b"],
        out["zeta"],
        success,
    )
collector.shutdown()
