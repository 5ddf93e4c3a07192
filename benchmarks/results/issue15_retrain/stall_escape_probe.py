"""Are the 30-agent failures escapable by the policy's own noise where a team stalls?

    python3 benchmarks/results/issue15_retrain/stall_escape_probe.py SET K BETA NEIGH

(tenth session; SET = sets/v32_m30 or sets/v64_m30: `maif generate map_size=32|64
formation_size=9 agents=30 num=50 seed=8000`, validation sets apart from every table's; the
packaged model at network lam 0.6, Boltzmann beta 50, seed 0; one thread.) With K > 0 every
agent that is off its goal and has not moved for K steps, and with NEIGH = 1 also every agent on
its goal 4-adjacent to such an agent, samples its action from ``softmax(BETA * omega^T Q)`` (the
same network's values at a higher temperature) instead of the beta-50 action; K = 0 is the pure
policy. A probe, not the solver: it copies the rollout of ``maif.solvers.rollout`` without the
subset step and the shield, and prints success, mean makespan, F_avg and MIX(0.5) over the
successful instances.
"""

import statistics
import sys

import torch
from torchrl.envs import ExplorationType, set_exploration_type
from torchrl.envs.utils import step_mdp

import maif.solvers.rollout as R
from maif.data.instances import load_instances
from maif.metrics import path_metrics
from maif.modules.keys import ACTION_KEY, SCALAR_VALUE_KEY
from maif.solvers.learned import PACKAGED_CHECKPOINT, load_policy_network

K, BETA, NEIGH = int(sys.argv[2]), float(sys.argv[3]), sys.argv[4] == "1"


def escape_rollout(env, policy, max_steps, stochastic, shield_grid=None):
    with set_exploration_type(ExplorationType.RANDOM):
        td = env.reset()
        n = td.shape[0]
        positions = [td["agents", "position"]]
        finished = torch.zeros(n, dtype=torch.bool)
        makespan = torch.full((n,), -1, dtype=torch.int64)
        still = torch.zeros(positions[0].shape[:2], dtype=torch.int64)  # steps without a move
        for t in range(1, max_steps + 1):
            if bool(finished.any()):
                td.set("_step", ~finished[:, None])
            td = R._act(policy, td, finished)
            here = positions[-1]
            on_goal = (here == td["agents", "goal"]).all(-1)
            stuck = (still >= K) & ~on_goal
            hot = stuck.clone()
            if NEIGH:
                adjacent = (here[:, :, None] - here[:, None]).abs().sum(-1) == 1
                hot |= on_goal & (adjacent & stuck[:, None, :]).any(-1)
            hot &= ~finished[:, None]
            if bool(hot.any()):
                values = td.get(SCALAR_VALUE_KEY)[hot]
                sample = torch.distributions.Categorical(logits=BETA * values).sample()
                action = td.get(ACTION_KEY).clone()
                action[hot] = torch.nn.functional.one_hot(sample, 5).to(action)
                td.set(ACTION_KEY, action)
            td = env.step(td)
            nxt = td["next"]
            pos = nxt["agents", "position"]
            still = torch.where((pos != here).any(-1), 0, still + 1)
            positions.append(torch.where(finished[:, None, None], here, pos))
            done = nxt["done"].reshape(-1) & ~finished
            makespan[nxt["terminated"].reshape(-1) & done] = t
            finished |= done
            if bool(finished.all()):
                break
            td = step_mdp(td)
    return {
        "paths": torch.stack(positions, 2),
        "success": makespan >= 0,
        "makespan": makespan,
        "runtime_s": torch.zeros(n, dtype=torch.float64),
        "collisions": torch.zeros(n, dtype=torch.int64),
    }


if K > 0:
    R._rollout = escape_rollout
torch.set_num_threads(1)
net, fov = load_policy_network(PACKAGED_CHECKPOINT)
insts = load_instances(sys.argv[1])
out = R.policy_rollout(net, insts, lam=0.6, beta=50.0, fov=fov)
solved = out["success"].nonzero().flatten().tolist()
rows = [
    path_metrics(out["paths"][i, :, : int(out["makespan"][i]) + 1], insts["goals"][i])
    for i in solved
]
mk = statistics.mean(r["makespan"] for r in rows)
fa = statistics.mean(r["F_avg"] for r in rows)
print(
    f"{sys.argv[1]} K={K} beta={BETA:g} neighbours={int(NEIGH)}: success "
    f"{len(solved) / insts.shape[0]:.2f}, makespan {mk:.2f}, F_avg {fa:.2f}, MIX(0.5) "
    f"{0.5 * (mk + fa):.2f}"
)
