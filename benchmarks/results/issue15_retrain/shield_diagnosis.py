"""Why the CS-PIBT shield rescues the third model's 30-agent jams and few of the fourth's.

    python3 benchmarks/results/issue15_retrain/shield_diagnosis.py SET FOURTH.pt THIRD.pt

(ninth session: SET = benchmarks/.cache/instances/L32_f9_M30_d0.1_n100_s0, FOURTH =
src/maif/checkpoints/mfceq.pt, THIRD = `git show 22bbc83:src/maif/checkpoints/mfceq.pt`;
1 thread, ~3 minutes.) For each model, Boltzmann beta 50, seed 0:

1. shielded success with the shield's fallback order from the network (omega^T Q, as shipped)
   and from the Manhattan distance to the goal after the move (the policy's action first in
   both), beside the pure policy, at lam 0.6 and 0.65;
2. in the instances the pure policy fails at lam 0.6: the share of an off-goal agent's steps in
   which it stays put, and the moves the env blocked (counted over all agents, so the rest, the
   agents' own waits, is a lower bound).
"""

import sys

import numba
import torch

import maif.solvers.rollout as R
from maif.data.instances import load_instances
from maif.solvers.learned import load_policy_network
from maif.solvers.shield import cs_pibt

DELTA = torch.tensor([[-1, 0], [1, 0], [0, -1], [0, 1], [0, 0]])
SHIPPED_STEP = R._shield_step


def manhattan_step(td, grid, priorities):
    """The shield with the fallback order by the distance to the goal after each move."""
    action = td.get(R.ACTION_KEY)
    pos = td.get(("agents", "position")).cpu()
    goal = td.get(("agents", "goal")).cpu()
    scores = -(pos[..., None, :] + DELTA - goal[..., None, :]).abs().sum(-1).to(torch.float64)
    shielded = cs_pibt(grid, pos, scores, priorities, first=action.argmax(-1).cpu())
    td.set(R.ACTION_KEY, torch.nn.functional.one_hot(shielded, action.shape[-1]).to(action))


def main(path: str, fourth: str, third: str) -> None:
    torch.set_num_threads(1)
    numba.set_num_threads(1)
    inst = load_instances(path)
    for name, ck in (("fourth", fourth), ("third", third)):
        net, fov = load_policy_network(ck)
        for lam in (0.6, 0.65):
            for mode, step in (("omega^T Q", SHIPPED_STEP), ("manhattan", manhattan_step)):
                R._shield_step = step
                out = R.policy_rollout(net, inst, lam=lam, fov=fov, beta=50.0, shield="pibt")
                print(
                    f"{name} lam {lam} shield, fallback {mode}: {out['success'].float().mean():.2f}"
                )
            R._shield_step = SHIPPED_STEP
            out = R.policy_rollout(net, inst, lam=lam, fov=fov, beta=50.0)
            print(f"{name} lam {lam} pure policy: {out['success'].float().mean():.2f}")
        out = R.policy_rollout(net, inst, lam=0.6, fov=fov, beta=50.0)
        p, bad = out["paths"], ~out["success"]
        off = (p[:, :, :-1] != inst["goals"][:, :, None, :]).any(-1)
        stay = (p[:, :, 1:] == p[:, :, :-1]).all(-1)
        n_off = off[bad].sum().item()
        stays = (off & stay)[bad].sum().item()
        blocked = out["collisions"][bad].sum().item()
        print(
            f"{name}, the {int(bad.sum())} failed instances at lam 0.6: an off-goal agent stays "
            f"in {100 * stays / n_off:.1f} % of its {n_off} steps; blocked moves (all agents') "
            f"{100 * blocked / n_off:.1f} points, so its own waits >= "
            f"{100 * (stays - blocked) / n_off:.1f}"
        )


if __name__ == "__main__":
    main(*sys.argv[1:4])
