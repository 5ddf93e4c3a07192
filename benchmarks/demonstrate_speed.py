"""Speed and size of ``maif demonstrate`` (issue 12): instances/s and bytes per 1,000 instances.

For each setting and solver: plan ``--num`` seeded paper-protocol instances with the evaluation
runner (``--workers`` processes, as ``maif demonstrate solvers=... workers=N`` does), then replay
and write them with :func:`maif.data.make_demonstrations` (the same call the command makes, fed
the solution set just planned, so the two phases are timed apart). Reports instances/s of the
planning, of the replay + write, and of both together (what ``maif demonstrate`` costs end to
end), the dataset size on disk per 1,000 instances with the default 11-preference grid (one
source wins every preference, so each plan is stored 11 times) and per distinct plan transition,
and, with ``--pair``, which of SPP and SWARM wins each preference when both are sources.

Usage::

    python benchmarks/demonstrate_speed.py --num 20 --workers 2 --threads 1
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import tempfile
import time
from pathlib import Path

SETTINGS = {"32x32/10": (32, 9, 10), "48x48/16": (48, 9, 16)}
SOLVERS = {"spp": ("spp", {"lam": 0.5}), "swarm": ("swarm", {"w": 1.0})}


def _du(path: Path) -> int:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--num", type=int, default=20, help="instances per setting")
    p.add_argument("--workers", type=int, default=2, help="planner processes")
    p.add_argument("--threads", type=int, default=1, help="torch threads of the replay")
    p.add_argument("--settings", nargs="*", default=list(SETTINGS))
    p.add_argument("--solvers", nargs="*", default=list(SOLVERS))
    p.add_argument("--pair", action="store_true", help="also label SPP vs SWARM together")
    p.add_argument("--seed", type=int, default=12)
    p.add_argument("--json", help="write the rows here")
    a = p.parse_args()

    import torch

    torch.set_num_threads(a.threads)
    from maif.data import make_demonstrations
    from maif.envs.generator import InstanceGenerator
    from maif.evaluation.runner import run_solver
    from maif.evaluation.solvers import make_solver

    rows = []
    for name in a.settings:
        L, f, M = SETTINGS[name]
        inst = InstanceGenerator(L, f, M, density=0.1, seed=a.seed).sample(a.num)
        planned = {}
        for key in a.solvers:
            solver_name, opts = SOLVERS[key]
            t0 = time.perf_counter()
            res = run_solver(make_solver(solver_name, **opts), inst, a.workers, progress=False)
            t_plan = time.perf_counter() - t0
            planned[key] = res.solutions
            with tempfile.TemporaryDirectory() as d:
                t0 = time.perf_counter()
                info = make_demonstrations(
                    inst, Path(d) / "demos", solutions=[(key, res.solutions)]
                )
                t_replay = time.perf_counter() - t0
                size = _du(Path(d) / "demos")
            c = info["counts"]
            row = {
                "setting": name,
                "solver": f"{solver_name}({','.join(f'{k}={v}' for k, v in opts.items())})",
                "instances": a.num,
                "solved": int(res.solutions["success"].sum()),
                "plan_inst_per_s": a.num / t_plan,
                "replay_inst_per_s": a.num / t_replay,
                "total_inst_per_s": a.num / (t_plan + t_replay),
                "rows": c["transitions"],
                "distinct_rows": c["distinct_plan_transitions"],
                "replayed_agent_steps_per_s": c["distinct_plan_transitions"] * M / t_replay,
                "MB_per_1000_instances": size / a.num * 1000 / 1e6,
                "KB_per_row": size / max(c["transitions"], 1) / 1e3,
            }
            rows.append(row)
            print(json.dumps(row), flush=True)
        if a.pair and len(planned) == 2:
            with tempfile.TemporaryDirectory() as d:
                info = make_demonstrations(inst, Path(d) / "demos", solutions=list(planned.items()))
            wins = {lam: {k: v for k, v in w.items() if v} for lam, w in info["wins"].items()}
            print(json.dumps({"setting": name, "wins": wins}), flush=True)
            rows.append({"setting": name, "wins": wins})
    load = os.getloadavg()
    meta = {
        "cpu": platform.processor() or platform.machine(),
        "nproc": os.cpu_count(),
        "load_avg_at_end": load,
        "torch": __import__("torch").__version__,
        "git": subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True
        ).stdout.strip(),
    }
    print(json.dumps(meta))
    if a.json:
        Path(a.json).write_text(json.dumps({"meta": meta, "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
