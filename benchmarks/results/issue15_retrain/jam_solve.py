"""Issue 15, nineteenth session: how many jams does a checkpoint resolve from the jam itself?

Rolls a checkpoint's pure policy (raw network preference ``LAM``, Boltzmann beta 50, seeds 0 and
1, 256 steps, fresh stall counters) out on the jam sets of ``jam_sets.sh``
(``DIR/L32_M30``, ``L48_M30``, ``L64_M30``) and prints the instances solved per set and seed.
``sets/jam`` are the jams legs v5o / v5p trained on; ``sets/jam_val`` the fifth model's jams on
new instances (seeds 2601-2603), which no leg saw.

Usage::

    python3 benchmarks/results/issue15_retrain/jam_solve.py CKPT LAM DIR
"""

from __future__ import annotations

import sys

from maif.data import load_instances
from maif.solvers.learned import load_policy_network
from maif.solvers.rollout import policy_rollout


def main() -> None:
    checkpoint, lam, root = sys.argv[1], float(sys.argv[2]), sys.argv[3]
    net, fov = load_policy_network(checkpoint)
    for L in (32, 48, 64):
        insts = load_instances(f"{root}/L{L}_M30")
        for seed in (0, 1):
            out = policy_rollout(net, insts, lam=lam, max_steps=256, fov=fov, beta=50.0, seed=seed)
            solved, n = int(out["success"].sum()), insts.shape[0]
            print(checkpoint, lam, root, L, seed, solved, n, flush=True)


if __name__ == "__main__":
    main()
