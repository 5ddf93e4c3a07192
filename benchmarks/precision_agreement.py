"""Greedy actions of the shipped model in bf16 vs fp32, on the same states.

    python3 benchmarks/precision_agreement.py [--instances 64] [--map-size 32] [--agents 10]

Rolls the fp32 greedy policy (``omega = (lam, 1 - lam)``) out on generated instances and, at
every step, also computes the bf16 greedy action of every agent still acting on the same
state. Reports the share of agent-steps where they agree, and how far apart the two
precisions' scalarised Q-values are. Used by ``tests/modules/test_precision.py`` on fewer
instances.
"""

from __future__ import annotations

import argparse
import copy
import json

import torch
from torchrl.envs import Compose, ExplorationType, TransformedEnv, set_exploration_type
from torchrl.envs.utils import step_mdp

from maif.envs import InstanceGenerator, MAiFEnv, PreferenceTransform, StillCounter
from maif.modules import make_mfq_policy, set_precision
from maif.solvers.learned import PACKAGED_CHECKPOINT, load_policy_network


@torch.no_grad()
def agreement(
    value_network, instances, lam: float = 0.5, max_steps: int = 256, fov: int = 9
) -> dict[str, float]:
    """Agreement of bf16 and fp32 greedy actions along the fp32 greedy rollouts of ``instances``.

    Returns:
        ``{"agent_steps", "agree", "agreement", "max_abs_q_diff", "max_abs_q"}``; an agent-step
        is one agent of one unfinished episode at one step.
    """
    fp32 = set_precision(copy.deepcopy(value_network), "fp32")
    bf16 = set_precision(copy.deepcopy(value_network), "bf16")
    pol32 = make_mfq_policy(fp32, exploration="greedy")
    pol16 = make_mfq_policy(bf16, exploration="greedy")
    env = TransformedEnv(
        MAiFEnv(instances=instances, batch_size=[instances.shape[0]], fov=fov, max_steps=max_steps),
        Compose(PreferenceTransform(lam=lam), StillCounter()),  # the stall input, where read
    )
    n = agree = 0
    qdiff = qmax = 0.0
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td = env.reset()
        active = torch.ones(td.shape[0], dtype=torch.bool)
        for _ in range(max_steps):
            a32 = pol32(td.clone())
            a16 = pol16(td.clone())
            same = (a32["agents", "action"] == a16["agents", "action"]).all(-1)  # [B, M]
            n += int(same[active].numel())
            agree += int(same[active].sum())
            v32, v16 = a32["agents", "scalar_action_value"], a16["agents", "scalar_action_value"]
            qdiff = max(qdiff, float((v32 - v16)[active].abs().max()))
            qmax = max(qmax, float(v32[active].abs().max()))
            td = env.step(a32.set("_step", active[:, None]))  # finished episodes sit out
            active = active & ~td["next", "done"].reshape(-1)
            if not bool(active.any()):
                break
            td = step_mdp(td)
    return {
        "agent_steps": n,
        "agree": agree,
        "agreement": agree / max(n, 1),
        "max_abs_q_diff": qdiff,
        "max_abs_q": qmax,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--instances", type=int, default=64)
    p.add_argument("--map-size", type=int, default=32)
    p.add_argument("--agents", type=int, default=10)
    p.add_argument("--formation-size", type=int, default=9)
    p.add_argument("--lam", type=float, default=0.5)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    net, fov = load_policy_network(PACKAGED_CHECKPOINT)
    insts = InstanceGenerator(a.map_size, a.formation_size, a.agents, seed=a.seed).sample(
        a.instances
    )
    res = agreement(net, insts, lam=a.lam, fov=fov)
    print(json.dumps({**vars(a), **res}))


if __name__ == "__main__":
    main()
