"""Does a checkpoint's greedy policy make way in a stall? (issue 15, thirteenth session)

Reads demonstration rows that carry the stall counters (``maif demonstrate ...
model.still_steps=K``), puts every agent-step in one of three groups by the stall escape's rule
(:meth:`maif.solvers.escape.StallEscape.stalled`, read from the rows by
``DemonstrationMarginLoss.stall_view``): **stuck** (off its goal, still for ``patience``
steps), **seated beside** (on its goal, 4-adjacent to a stuck agent), **seated elsewhere** (on
its goal, no stuck neighbour). For each checkpoint it reports the share of each group where the
network's greedy action ``argmax_a omega^T Q`` (at the row's preference) is a move, and the mean
gap ``omega^T Q(wait) - max_move omega^T Q(move)`` (> 0: the agent waits). A policy that makes
way moves in the second group and not in the third.

Usage::

    python3 benchmarks/results/issue15_retrain/stall_greedy_probe.py DEMOS CKPT [CKPT ...]
"""

from __future__ import annotations

import argparse
import sys

import torch
from tensordict import TensorDict

from maif.data.trajectories import load_transitions
from maif.objectives import DemonstrationMarginLoss
from maif.solvers.escape import StallEscape
from maif.solvers.learned import load_policy_network


def groups(rows: TensorDict, patience: int, net) -> dict[str, torch.Tensor]:
    """The three groups ``[N, M]``, read as the margin loss on ``net`` reads a stall."""
    rule = StallEscape(patience)
    on_goal, adjacent, still = DemonstrationMarginLoss(net, stall=rule).stall_view(rows)
    hot = rule.stalled(on_goal, adjacent, still)
    return {
        "stuck": hot & ~on_goal,
        "seated beside": hot & on_goal,
        "seated elsewhere": on_goal & ~hot,
    }


@torch.no_grad()
def wait_gaps(ckpt: str, rows: TensorDict, chunk: int = 256) -> torch.Tensor:
    """``[N, M]`` ``omega^T Q(wait) - max_move omega^T Q(move)`` of every agent-step."""
    net, _ = load_policy_network(ckpt)
    out = []
    for i in range(0, rows.shape[0], chunk):
        td = rows[i : i + chunk].select(*net.in_keys).clone()
        q = net(td)["agents", "action_value"]
        omega = td["preference"].to(q.dtype)
        scal = torch.einsum("nk,nmak->nma", omega, q)
        out.append(scal[..., 4] - scal[..., :4].amax(-1))
    return torch.cat(out)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("demos")
    p.add_argument("checkpoints", nargs="+")
    p.add_argument("--patience", type=int, default=3)
    args = p.parse_args(argv)
    rows = load_transitions(args.demos)
    g = groups(rows, args.patience, load_policy_network(args.checkpoints[0])[0])
    demo_moves = rows["agents", "action"].argmax(-1) != 4
    sizes = ", ".join(f"{k} {int(v.sum())}" for k, v in g.items())
    print(f"{args.demos}: {rows.shape[0]} rows x {rows['agents'].shape[1]} agents; {sizes}")
    print("| checkpoint | " + " | ".join(f"moves, {k} | wait gap" for k in g) + " |")
    print("|---|" + "---|---|" * len(g))
    demo = " | ".join(f"{demo_moves[v].float().mean():.3f} | -" for v in g.values())
    print(f"| the demonstrations | {demo} |")
    for ck in args.checkpoints:
        gap = wait_gaps(ck, rows)
        cells = [f"{(gap[v] < 0).float().mean():.3f} | {gap[v].mean():.3f}" for v in g.values()]
        print(f"| {ck} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
