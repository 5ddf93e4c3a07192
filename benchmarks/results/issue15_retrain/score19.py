"""Issue 15, nineteenth session: score checkpoints on the calibration validation sets.

For each checkpoint, the pure policy (Boltzmann beta 50, seed 0, as ``maif calibrate`` runs it)
at raw network preferences on the validation sets of ``calibrate18.sh`` and ``calibrate18b.sh``
(seeds 1801-1820 and 1901-1913; never the paper tables' test sets, seed 0), both sets of one
setting pooled: success rate, and MIX(0.5) over the successes. One CSV line per checkpoint,
setting and preference; the fifth model's line at lam 0.65 equals its calibration tables'.

Usage::

    python3 benchmarks/results/issue15_retrain/score19.py OUT.csv NAME=CKPT ... [--lams 0.65,0.7]
        [--settings L32_M30,L48_M30,L64_M30] [--seed 0]
"""

from __future__ import annotations

import argparse
import csv
import logging
from pathlib import Path

import torch

from maif.data import load_instances
from maif.metrics import path_metrics
from maif.solvers.learned import load_policy_network
from maif.solvers.rollout import policy_rollout

log = logging.getLogger("score19")
SETS = ("sets/cal18", "sets/cal18b")


def score(net, fov: int, insts, lam: float, seed: int = 0) -> tuple[int, list[float]]:
    out = policy_rollout(net, insts, lam=lam, max_steps=256, fov=fov, beta=50.0, seed=seed)
    mixes = []
    for i in out["success"].nonzero().flatten().tolist():
        T = int(out["makespan"][i])
        m = path_metrics(out["paths"][i, :, : T + 1], insts["goals"][i])
        mixes.append(0.5 * m["makespan"] + 0.5 * m["F_avg"])
    return len(mixes), mixes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out")
    ap.add_argument("checkpoints", nargs="+", help="NAME=PATH")
    ap.add_argument("--lams", default="0.65")
    ap.add_argument("--settings", default="L32_M30,L48_M30,L64_M30")
    ap.add_argument("--seed", type=int, default=0, help="seeds the Boltzmann sampling")
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    lams = [float(x) for x in args.lams.split(",")]
    sets = {
        name: torch.cat([load_instances(Path(d) / name).to_tensordict() for d in SETS])
        for name in args.settings.split(",")
    }
    new = not Path(args.out).exists()
    with open(args.out, "a", newline="") as f:
        w = csv.writer(f)
        if new:
            w.writerow(["name", "setting", "lam", "seed", "n", "success", "MIX(0.5)"])
        for spec in args.checkpoints:
            name, path = spec.split("=", 1)
            net, fov = load_policy_network(path)
            for setting, insts in sets.items():
                for lam in lams:
                    solved, mixes = score(net, fov, insts, lam, args.seed)
                    n = insts.shape[0]
                    mix = sum(mixes) / len(mixes) if mixes else float("nan")
                    row = [name, setting, lam, args.seed, n, f"{solved / n:.3f}", f"{mix:.2f}"]
                    w.writerow(row)
                    f.flush()
                    log.info(
                        "%s %s lam %g: %d/%d solved, MIX(0.5) %.2f",
                        name,
                        setting,
                        lam,
                        solved,
                        n,
                        mix,
                    )


if __name__ == "__main__":
    main()
