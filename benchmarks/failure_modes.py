"""Why a learned policy fails: where the agents of its unsolved instances end up.

Rolls a checkpoint's policy out on instance sets (:func:`maif.solvers.rollout.policy_rollout`,
the solver's Boltzmann policy at ``--beta`` or greedy) and, for every unsolved instance, looks
at the agents that are not on their goals when the step limit ends it: how far they are from
their goals (L1), how many steps ago they last moved, and whether the cells next to them that
are nearer their goals are held by agents that sit on their own goals ("blocked by a finished
agent"). An instance is a **last-mile stall** when every agent off its goal is within
``--near`` cells of it and none moved in the last ``--window`` steps: the team has all but
arrived and waits for ever, the deadlock a collision shield (``solver.shield=pibt``) resolves.

Usage::

    python3 benchmarks/failure_modes.py --checkpoint src/maif/checkpoints/mfceq.pt \\
        --preference 0.8 sets/val20 sets/val30

Example:
    >>> import torch
    >>> goals = torch.tensor([[[0, 2], [0, 1]]])  # agent 0 wants (0, 2), agent 1 sits on (0, 1)
    >>> paths = torch.tensor([[[[0, 0]] * 4, [[0, 1]] * 4]])  # nobody moves for 3 steps
    >>> r = stall_report(paths, goals, torch.tensor([False]), window=3, near=3)[0]
    >>> r["off_goal"], r["distance"], r["idle_steps"], r["blocked_by_finished"], r["stall"]
    ([0], [2], [3], [1], True)
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "src"))

log = logging.getLogger("failure_modes")

_STEPS = torch.tensor([[1, 0], [-1, 0], [0, 1], [0, -1]])


def stall_report(
    paths: torch.Tensor,
    goals: torch.Tensor,
    success: torch.Tensor,
    window: int = 100,
    near: int = 3,
) -> list[dict]:
    """One record per unsolved instance of a rollout.

    Args:
        paths: ``[N, M, T+1, 2]`` cells per step (a finished episode repeats its last cell).
        goals: ``[N, M, 2]`` the goals the episode ended with (after a dynamic switch: the
            switched ones).
        success: ``[N]`` whether each instance was solved.
        window: steps without a move that make an off-goal agent idle for good.
        near: largest L1 distance to its goal of a stalled agent.

    Returns:
        For each unsolved instance ``n``: ``{"instance", "off_goal" (agent indices),
        "distance" (L1 to goal), "idle_steps" (steps since the agent last moved, up to T),
        "blocked_by_finished" (neighbour cells nearer its goal held by agents on their own
        goals), "stall" (all off-goal agents within ``near`` and idle for ``window`` steps)}``.

    Raises:
        ValueError: shapes that disagree (naming them) or ``window`` / ``near`` below 1.
    """
    if paths.ndim != 4 or paths.shape[-1] != 2:
        raise ValueError(f"paths must be [N, M, T+1, 2], got {tuple(paths.shape)}")
    N, M, T1, _ = paths.shape
    if tuple(goals.shape) != (N, M, 2) or tuple(success.shape) != (N,):
        raise ValueError(
            f"goals {tuple(goals.shape)} and success {tuple(success.shape)} must be "
            f"[{N}, {M}, 2] and [{N}] for paths {tuple(paths.shape)}"
        )
    if window < 1 or near < 1:
        raise ValueError(f"window and near must be >= 1, got {window} and {near}")
    final = paths[:, :, -1]  # [N, M, 2]
    moved = (paths[:, :, 1:] != paths[:, :, :-1]).any(-1)  # [N, M, T]
    steps = torch.arange(1, T1, device=paths.device)
    last_move = torch.where(moved, steps, torch.zeros_like(steps)).amax(-1)  # [N, M], 0 = never
    idle = (T1 - 1) - last_move
    out = []
    for n in torch.nonzero(~success.bool()).flatten().tolist():
        on_goal = (final[n] == goals[n]).all(-1)  # [M]
        finished = {tuple(c) for c in final[n][on_goal].tolist()}
        off = torch.nonzero(~on_goal).flatten().tolist()
        dist, blocked = [], []
        for m in off:
            d = int((final[n, m] - goals[n, m]).abs().sum())
            nbrs = final[n, m] + _STEPS
            nearer = (nbrs - goals[n, m]).abs().sum(-1) < d
            blocked.append(sum(tuple(c) in finished for c in nbrs[nearer].tolist()))
            dist.append(d)
        idle_m = [int(idle[n, m]) for m in off]
        stall = bool(off) and all(d <= near for d in dist) and all(i >= window for i in idle_m)
        out.append(
            {
                "instance": n,
                "off_goal": off,
                "distance": dist,
                "idle_steps": idle_m,
                "blocked_by_finished": blocked,
                "stall": stall,
            }
        )
    return out


def summarise(name: str, success: torch.Tensor, records: list[dict]) -> str:
    """A markdown row: the set, its success, failures, stalls, and the off-goal agents."""
    n_fail = len(records)
    stalls = sum(r["stall"] for r in records)
    agents = sum(len(r["off_goal"]) for r in records)
    blocked = sum(b > 0 for r in records for b in r["blocked_by_finished"])
    dists = [d for r in records for d in r["distance"]]
    mean_d = f"{sum(dists) / len(dists):.1f}" if dists else "-"
    return (
        f"| {name} | {int(success.numel())} | {float(success.float().mean()):.2f} | {n_fail} | "
        f"{stalls} | {agents} | {mean_d} | {blocked} |"
    )


HEADER = (
    "| set | instances | success | unsolved | last-mile stalls | agents off goal | "
    "mean L1 to goal | of them blocked by a finished agent |\n|---|---|---|---|---|---|---|---|"
)


def main(argv: list[str] | None = None) -> int:
    from maif.data import load_instances
    from maif.solvers.learned import PACKAGED_CHECKPOINT, load_policy_network
    from maif.solvers.rollout import policy_rollout

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("sets", nargs="+", type=Path, help="instance-set directories (maif generate)")
    p.add_argument("--checkpoint", default=str(PACKAGED_CHECKPOINT))
    p.add_argument("--preference", type=float, default=0.8, help="network lam")
    p.add_argument("--beta", type=float, default=50.0, help="Boltzmann beta (0: greedy)")
    p.add_argument("--shield", default=None, help="pibt: run through the collision shield")
    p.add_argument("--window", type=int, default=100, help="idle steps of a stalled agent")
    p.add_argument("--near", type=int, default=3, help="largest L1 of a stalled agent")
    p.add_argument("--max-steps", type=int, default=256)
    p.add_argument("--verbose", action="store_true", help="one line per unsolved instance")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    net, fov = load_policy_network(args.checkpoint)
    lines = [HEADER]
    for path in args.sets:
        insts = load_instances(path)
        out = policy_rollout(
            net,
            insts,
            lam=args.preference,
            max_steps=args.max_steps,
            fov=fov,
            beta=args.beta or None,
            shield=args.shield,
        )
        goals = insts["goals"]
        if "goals_switch" in insts.keys():  # the episode ends on the switched goals
            T = out["paths"].shape[2] - 1
            switched = (insts["switch_step"] > 0) & (insts["switch_step"] <= T)
            goals = torch.where(switched[:, None, None], insts["goals_switch"], goals)
        records = stall_report(out["paths"], goals, out["success"], args.window, args.near)
        lines.append(summarise(path.name, out["success"], records))
        if args.verbose:
            for r in records:
                log.info("%s: %s", path.name, r)
    log.info("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
