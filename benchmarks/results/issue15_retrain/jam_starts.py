"""Issue 15, nineteenth session: instances that start where a policy jams.

Rolls a checkpoint's policy out on an instance set (the evaluation policy: network lam, Boltzmann
beta) and, for every instance it fails, writes new instances on the same map with the same goals
whose starts are the team's positions at the onset of its final stall: the first step at which
the number of agents on their goals reached the maximum of the whole rollout (after it, nobody
new arrives), and ``--before`` steps earlier (the approach into the jam). A training level that
draws from these sets (``curriculum.levels=[{..., instances: [DIR], instances_share: S}]``) puts
the learner's episodes into the states its policy does not resolve, instead of spending most of
their frames on the approach every episode repeats.

Usage::

    python3 benchmarks/results/issue15_retrain/jam_starts.py CKPT SET OUT [--lam 0.65]
        [--beta 50] [--before 16] [--seed 0]

The cut steps are clipped into ``[8, max_steps - 64]``, so every jam instance leaves the policy
at least 64 steps. Instances whose two cuts coincide are written once.
"""

from __future__ import annotations

import argparse
import logging

import torch

from maif.data import load_instances, make_instance_set, save_instances
from maif.solvers.learned import load_policy_network
from maif.solvers.rollout import policy_rollout

log = logging.getLogger("jam_starts")


def stall_onset(paths: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
    """``[N]``: the first step at which each rollout's count of agents on their goals reached
    its maximum over the rollout (``paths [N, M, T+1, 2]``, ``goals [N, M, 2]``)."""
    on_goal = (paths == goals[:, :, None]).all(-1).sum(1)  # [N, T+1]
    return (on_goal == on_goal.max(1, keepdim=True).values).int().argmax(1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint")
    ap.add_argument("instances")
    ap.add_argument("out")
    ap.add_argument("--lam", type=float, default=0.65)
    ap.add_argument("--beta", type=float, default=50.0)
    ap.add_argument("--before", type=int, default=16)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-steps", type=int, default=256)
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")

    insts = load_instances(args.instances)
    if "goals_switch" in insts.keys():
        raise SystemExit(f"{args.instances}: dynamic instances are not supported here")
    net, fov = load_policy_network(args.checkpoint)
    out = policy_rollout(
        net, insts, lam=args.lam, max_steps=args.max_steps, fov=fov, beta=args.beta, seed=args.seed
    )
    failed = (~out["success"]).nonzero().flatten()
    paths, goals = out["paths"][failed], insts["goals"][failed]
    onset = stall_onset(paths, goals).clamp(8, args.max_steps - 64)
    cuts = torch.stack([onset, (onset - args.before).clamp(min=8)], 1)  # [F, 2]
    rows, starts = [], []
    for k in range(failed.numel()):
        for t in sorted(set(cuts[k].tolist())):
            rows.append(int(failed[k]))
            starts.append(paths[k, :, t])
    idx = torch.tensor(rows, dtype=torch.int64)
    td = make_instance_set(insts["grid"][idx], torch.stack(starts), insts["goals"][idx])
    save_instances(td, args.out)
    log.info(
        "%s: the policy failed %d of %d instances (lam %g, beta %g); stall onsets: median %d, "
        "range %d-%d; wrote %d jam instances to %s",
        args.instances,
        failed.numel(),
        insts.shape[0],
        args.lam,
        args.beta,
        int(onset.median()) if onset.numel() else -1,
        int(onset.min()) if onset.numel() else -1,
        int(onset.max()) if onset.numel() else -1,
        td.shape[0],
        args.out,
    )


if __name__ == "__main__":
    main()
