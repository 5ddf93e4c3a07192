"""How a run's vector Q-values drift: its checkpoints' values on one fixed set of states.

The formation reward ``-F^i`` is never positive, so the formation component ``Q2`` of every
vector Q-value is bounded above by 0; the scalarised envelope loss ``L_B`` alone (``zeta = 1``)
does not pin the vector components, and a drift of ``Q2`` above that bound shows a learner
whose vector values no longer mean returns. This script rolls one policy (``--rollout``,
default the shipped model; greedy at ``--preference``) out on an instance set, keeps the states
of every ``--every``-th step, and prints for each checkpoint, on those same states, at the
preference ``omega = (lam, 1 - lam)``:

- ``Q1``, ``Q2``: mean vector Q-values of the greedy action (``Q1`` includes any shaping);
- ``Q2 > 0``: the share of agent-states whose greedy ``Q2`` breaks its bound;
- ``omega^T Q``: the mean greedy scalarised value, and ``gap`` its mean lead over the second
  best action;
- ``optimism``: the mean of ``max_w' omega^T Q(s, a, w') - max_a omega^T Q(s, a, omega)`` over
  a grid of ``w'`` (what the envelope target's inner max adds beyond the preference itself).

Usage::

    python3 benchmarks/q_drift.py --instances sets/val20 runs/v2d/snap/*.pt

Example:
    >>> q = torch.tensor([[[[1.0, -2.0], [3.0, 1.0], [0.0, 0.0]]]])  # [N=1, M=1, A=3, 2]
    >>> s = greedy_stats(q, torch.tensor([0.5, 0.5]))
    >>> s["Q1"], s["Q2"], s["Q2>0"], s["wQ"], s["gap"]
    (3.0, 1.0, 1.0, 2.0, 2.0)
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "src"))

log = logging.getLogger("q_drift")


def greedy_stats(action_value: torch.Tensor, preference: torch.Tensor) -> dict[str, float]:
    """Means over agent-states of the greedy action's vector values ``[N, M, A, 2]``."""
    from maif.modules import scalarize

    scalar = scalarize(action_value, preference)  # [N, M, A]
    best = scalar.argmax(-1, keepdim=True)
    chosen = action_value.gather(-2, best.unsqueeze(-1).expand(*best.shape, 2)).squeeze(-2)
    top2 = scalar.topk(2, -1).values
    return {
        "Q1": float(chosen[..., 0].mean()),
        "Q2": float(chosen[..., 1].mean()),
        "Q2>0": float((chosen[..., 1] > 0).float().mean()),
        "wQ": float(top2[..., 0].mean()),
        "gap": float((top2[..., 0] - top2[..., 1]).mean()),
    }


@torch.no_grad()
def collect_states(instances, network, preference: float, steps: int, every: int):
    """States ``[K * B]`` of a greedy rollout of ``network``: every ``every``-th of ``steps``."""
    from torchrl.envs import TransformedEnv
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from maif.envs import MAiFEnv, StillCounter
    from maif.modules import make_mfq_policy

    # the stall counters too, for a network that reads them (model.still_steps > 0)
    env = TransformedEnv(MAiFEnv(instances=instances, batch_size=[len(instances)]), StillCounter())
    policy = make_mfq_policy(network, exploration="greedy")
    pref = torch.tensor([preference, 1 - preference])
    td, kept = env.reset(), []
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for t in range(steps):
            td["preference"] = pref.expand(len(instances), 2).clone()
            td = policy(td)
            if t % every == every // 2:
                kept.append(td.exclude("next").clone())
            _, td = env.step_and_maybe_reset(td)
    return torch.cat(kept, 0)


@torch.no_grad()
def drift_row(network, states, preference: float, grid: int = 11) -> dict[str, float]:
    """:func:`greedy_stats` of ``network`` on ``states`` plus the envelope's ``optimism``."""
    from maif.modules import scalarize

    pref = torch.tensor([preference, 1 - preference])

    def values(lam: float) -> torch.Tensor:
        s = states.clone()
        s["preference"] = torch.tensor([lam, 1 - lam]).expand(states.shape[0], 2).clone()
        return network(s)["agents", "action_value"]

    own = values(preference)
    row = greedy_stats(own, pref)
    best_own = scalarize(own, pref).amax(-1)
    best_any = torch.stack(
        [scalarize(values(float(w)), pref).amax(-1) for w in torch.linspace(0, 1, grid)]
    ).amax(0)
    row["optimism"] = float((torch.maximum(best_any, best_own) - best_own).mean())
    return row


def main(argv: list[str] | None = None) -> int:
    from maif.data import load_instances
    from maif.solvers.learned import PACKAGED_CHECKPOINT, load_policy_network

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("checkpoints", nargs="+", type=Path, help="checkpoints to compare")
    p.add_argument("--instances", type=Path, required=True, help="instance set (maif generate)")
    p.add_argument("--rollout", default=str(PACKAGED_CHECKPOINT), help="policy of the states")
    p.add_argument("--preference", type=float, default=0.8, help="network lam")
    p.add_argument("--steps", type=int, default=40, help="rollout steps")
    p.add_argument("--every", type=int, default=10, help="keep every k-th step's states")
    p.add_argument("--grid", type=int, default=11, help="w' grid of the optimism column")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if not 0.0 <= args.preference <= 1.0:
        p.error(f"--preference must lie in [0, 1], got {args.preference}")
    if args.steps < 1 or args.every < 1 or args.grid < 2:
        p.error("--steps and --every must be >= 1 and --grid >= 2")
    torch.manual_seed(0)
    rollout_net, _ = load_policy_network(args.rollout)
    states = collect_states(
        load_instances(args.instances), rollout_net, args.preference, args.steps, args.every
    )
    log.info("| checkpoint | Q1 | Q2 | Q2 > 0 | omega^T Q | gap | optimism |")
    log.info("|---|---|---|---|---|---|---|")
    for ck in args.checkpoints:
        net, _ = load_policy_network(ck)
        r = drift_row(net, states, args.preference, args.grid)
        log.info(
            "| %s | %.2f | %.2f | %.3f | %.2f | %.3f | %.3f |",
            ck,
            r["Q1"],
            r["Q2"],
            r["Q2>0"],
            r["wQ"],
            r["gap"],
            r["optimism"],
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
