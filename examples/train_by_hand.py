"""MFC-EQ built by hand from maif's modules: the loop MFCEQTrainer runs, then a greedy evaluation.

    python examples/train_by_hand.py                 # 12x12 maps, 3 agents, f = 3 (~2 min)
    python examples/train_by_hand.py --frames 8000   # a shorter run (the test's)

benchmarks/README.md records what it reaches (greedy success 0.94-1.00 over three seeds at the
default 48000 frames, about 100 s on 2 cores).

Success means the episode ended with ``("next", "terminated")`` (every agent on its goal), not
by truncation at ``max_steps``; the last line is the greedy success on fresh instances.
"""

from __future__ import annotations

import argparse
import logging

import torch
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import TransformedEnv
from torchrl.objectives import SoftUpdate

from maif.envs import InstanceGenerator, MAiFEnv, PreferenceTransform, ProgressBonus
from maif.modules import (
    MFQNetwork,
    MFQStateEncoder,
    ObservationEncoder,
    PreferenceConditionedHead,
    RelativePositionEncoder,
    make_mfq_policy,
    make_mfq_value_network,
)
from maif.objectives import EnvelopeMeanFieldLoss, HomotopySchedule
from maif.trainers import greedy_rollout

p = argparse.ArgumentParser()
p.add_argument("--frames", type=int, default=48_000, help="env steps (of the whole batch)")
p.add_argument("--warmup", type=int, default=512, help="transitions before the first update")
p.add_argument("--eval-episodes", type=int, default=64, help="fresh instances for the final eval")
p.add_argument("--seed", type=int, default=0)
args = p.parse_args()
logging.basicConfig(level=logging.INFO, format="%(message)s")
torch.manual_seed(args.seed)
L, F, M, T = 12, 3, 3, 48  # map size, formation size, agents, step limit

# environment: sampled instances, lam ~ U[0, 1) per episode, plus a shortest-path progress bonus
# on the path objective (training only: the env's success and metrics are unchanged)
gen = InstanceGenerator(map_size=L, formation_size=F, num_agents=M, seed=args.seed)
env = TransformedEnv(
    MAiFEnv(generator=gen, batch_size=[8], max_steps=T), PreferenceTransform(seed=args.seed)
)
# (ProgressBonus: kappa * (d_t - d_{t+1}), what the figures in benchmarks/README.md used;
# ShortestPathShaping(kappa, gamma=0.9) is the exact potential-based form with the loss's gamma)
env.append_transform(ProgressBonus(1.0))

# learner: a small shared Q-network, epsilon-greedy exploration whose random moves mostly follow
# the shortest-path channels (guide), the envelope loss with its target network
encoder = MFQStateEncoder(
    ObservationEncoder(channels=(16, 16), out_features=64),
    RelativePositionEncoder(3, channels=(8, 8), out_features=16),
    out_features=64,
)
value_net = make_mfq_value_network(MFQNetwork(encoder, PreferenceConditionedHead(64, hidden=64)))
policy = make_mfq_policy(
    value_net, exploration="epsilon", eps_init=1.0, eps_end=0.1, guide=0.8,
    annealing_num_steps=args.frames // 2,
)  # fmt: skip
loss = EnvelopeMeanFieldLoss(value_net, num_preferences=4)
loss.make_value_estimator(gamma=0.9)
target = SoftUpdate(loss, tau=0.01)
homotopy = HomotopySchedule(loss, num_steps=args.frames // 8)
optim = torch.optim.Adam(loss.value_network_params.values(True, True), lr=1e-3)

collector = Collector(
    env,
    policy,
    frames_per_batch=256,
    total_frames=args.frames,
    # the env already carries its transforms (preference, shaping) and the policy needs none:
    # without this the collector would try to register the policy's own transforms on the env
    auto_register_policy_transforms=False,
)
buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(50_000), batch_size=64)

frames = 0
for i, batch in enumerate(collector):
    frames += batch.numel()
    # keep only what the loss reads (its in_keys: observations, actions, mean actions,
    # preference, rewards, done flags of both steps): a smaller, faster buffer; strict=False
    # skips keys the batch does not hold
    buffer.extend(batch.reshape(-1).select(*loss.in_keys, strict=False))
    policy.module[-1].step(batch.numel())  # anneal epsilon
    if len(buffer) < args.warmup:
        continue
    for _ in range(16):
        out = loss(buffer.sample())
        (out["loss_a"] + out["loss_b"]).backward()
        torch.nn.utils.clip_grad_norm_(loss.value_network_params.values(True, True), 10.0)
        optim.step()
        optim.zero_grad()
        target.step()
        homotopy.step()
    done = batch["next", "done"]
    success = batch["next", "terminated"][done].float().mean().item() if done.any() else 0.0
    if i % 10 == 0:
        logging.info(
            "iter %d  frames %d  L_A %.3f  L_B %.3f  zeta %.2f  behaviour success %.2f",
            i, frames, out["l_a"], out["l_b"], out["zeta"], success,
        )  # fmt: skip
collector.shutdown()

# greedy evaluation on fresh instances (another seed) at lam = 0.5: success is an episode that
# ended terminated (all agents on their goals) within T steps
test_set = InstanceGenerator(L, F, M, seed=args.seed + 12_345).sample_set(args.eval_episodes)
value_net.eval()
result = greedy_rollout(value_net, test_set, lam=0.5, max_steps=T)
ok = result["success"]
makespan = result["makespan"][ok].float().mean().item() if ok.any() else float("nan")
logging.info(
    "final greedy success %.2f over %d instances (mean makespan %.1f)",
    ok.float().mean().item(), len(ok), makespan,
)  # fmt: skip
