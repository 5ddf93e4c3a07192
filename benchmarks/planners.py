"""Centralized baselines on the MFC-EQ paper's settings (Tables II, III, IV and Fig. 4).

Runs SPP and SWARM-MAPF through the same evaluator as ``maif evaluate`` (every plan is
validated) on seeded instance sets of the paper protocol (DESIGN §1) and prints markdown tables
with the paper's SPP / SWARM numbers beside ours. Means are over successful instances; the
success rate is over all.

Groups (``--groups``, default all):

- ``table2``: L in {32, 48, 64} x M in {10, 20, 30}, f = 9 (the paper does not state f for
  Table II; 9 is DESIGN's default), SPP lam = 0.5, SWARM w = 1.0.
- ``table3``: L in {32, 48, 64} x f in {7, 9, 11}, M = 16.
- ``table4``: dynamic formation, 32 x 32, f = 9, M in {10, 15, ..., 40}, switch at t = 30.
- ``sweep``: SPP lam in {0.1, 0.3, 0.5, 0.7, 0.9} and SWARM w in {1.0, 1.2, 1.4, 1.6} on
  32 x 32, f = 9, M = 20 (Fig. 4, large).
- ``jsa``: 20 x 20, f = 3, M = 3, density 0.15 (Fig. 4, small): JSA* eps in {1.0, ..., 1.8},
  SWARM w in {1.0, ..., 1.6}, SPP lam in {0.1, ..., 0.9}.

Usage::

    python benchmarks/planners.py --quick            # 10 instances per setting
    python benchmarks/planners.py --num 100          # the paper's 100 per setting
    python benchmarks/planners.py --groups table2 --workers 2 --json out.json
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import platform
import sys
import time

from maif.envs.generator import InstanceGenerator
from maif.evaluation.runner import run_solver
from maif.planners.jsa import JSA
from maif.planners.spp import SPP
from maif.planners.swarm import SWARM

# (L, M) -> paper (SPP, SWARM) rows of Table II: success, makespan, F_avg, MIX(0.5)
PAPER_T2 = {
    (32, 10): ((1.00, 48.30, 29.79, 39.05), (1.00, 59.32, 6.07, 32.70)),
    (32, 20): ((1.00, 49.03, 32.42, 40.73), (0.99, 63.17, 12.38, 37.78)),
    (32, 30): ((0.79, 51.54, 42.25, 46.90), (0.96, 59.09, 20.64, 39.87)),
    (48, 10): ((1.00, 80.44, 53.91, 67.18), (0.99, 98.10, 8.18, 53.14)),
    (48, 20): ((0.95, 82.07, 70.44, 76.26), (0.99, 108.84, 23.70, 66.27)),
    (48, 30): ((0.74, 84.92, 96.04, 90.48), (0.94, 101.52, 36.30, 68.91)),
    (64, 10): ((1.00, 113.38, 97.92, 105.65), (0.99, 144.54, 15.00, 79.77)),
    (64, 20): ((1.00, 114.56, 113.52, 114.04), (0.97, 156.03, 33.24, 94.64)),
    (64, 30): ((0.22, 115.59, 107.64, 111.62), (0.98, 142.65, 57.31, 99.98)),
}
# (L, f) -> Table III (M = 16)
PAPER_T3 = {
    (32, 7): ((0.94, 53.81, 44.66, 49.24), (1.00, 66.40, 12.37, 39.39)),
    (32, 9): ((1.00, 48.56, 29.34, 38.95), (1.00, 63.20, 9.10, 36.15)),
    (32, 11): ((1.00, 44.18, 20.80, 32.49), (1.00, 57.75, 7.03, 32.39)),
    (48, 7): ((0.98, 86.26, 82.85, 84.56), (1.00, 110.94, 19.84, 65.39)),
    (48, 9): ((0.93, 81.49, 65.74, 73.62), (0.96, 109.67, 21.03, 65.35)),
    (48, 11): ((1.00, 77.06, 60.65, 68.86), (1.00, 105.06, 15.12, 60.09)),
    (64, 7): ((0.87, 118.64, 115.38, 117.01), (0.99, 155.36, 31.07, 93.22)),
    (64, 9): ((1.00, 113.87, 108.57, 111.22), (1.00, 153.33, 25.95, 89.64)),
    (64, 11): ((1.00, 109.43, 97.68, 103.56), (0.95, 149.61, 23.02, 86.32)),
}
# M -> Table IV (dynamic, 32 x 32, f = 9)
PAPER_T4 = {
    10: ((1.00, 48.19, 127.90, 88.05), (0.98, 59.00, 172.40, 115.70)),
    15: ((1.00, 48.29, 132.71, 90.50), (1.00, 63.85, 210.82, 137.34)),
    20: ((0.97, 49.64, 141.18, 95.41), (1.00, 63.60, 208.28, 135.94)),
    25: ((0.72, 50.56, 149.61, 100.09), (1.00, 62.58, 204.33, 133.46)),
    30: ((0.90, 50.00, 146.82, 98.41), (0.98, 59.31, 187.08, 123.20)),
    35: ((0.48, 51.75, 163.40, 107.58), (0.94, 57.87, 189.64, 123.76)),
    40: ((0.25, 52.68, 168.64, 110.66), (0.81, 54.12, 165.05, 109.59)),
}

log = logging.getLogger("benchmarks.planners")


def run(solver, td, workers):
    t0 = time.perf_counter()
    res = run_solver(solver, td, workers=workers, progress=False)
    s = res.summary
    s["wall_s"] = time.perf_counter() - t0
    return s


def fmt(x, nd=2):
    return "–" if x is None else f"{x:.{nd}f}"


def row_cells(s):
    return [
        fmt(s["success_rate"]),
        fmt(s["makespan"]),
        fmt(s["F_avg"]),
        fmt(s["MIX(0.5)"]),
        fmt(s["runtime_s"], 3),
    ]


def paper_cells(p):
    return [fmt(v) for v in p]


def instances(n, seed, **kw):
    return InstanceGenerator(seed=seed, **kw).sample_set(n)  # as `maif generate` does


def table(title, key_name, settings, paper, args, records, **common):
    lines = [
        f"### {title}",
        "",
        f"| {key_name} | solver | success | makespan | F_avg | MIX(0.5) | runtime s | "
        f"paper success | paper makespan | paper F_avg | paper MIX(0.5) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for key, gen_kw in settings:
        td = instances(args.num, args.seed, **common, **gen_kw)
        for k, solver in enumerate(
            (SPP(lam=0.5, time_limit_s=args.time_limit), SWARM(w=1.0, time_limit_s=args.time_limit))
        ):
            s = run(solver, td, args.workers)
            records.append(
                {
                    "group": title,
                    "setting": gen_kw,
                    "solver": solver.name,
                    "param": 0.5 if k == 0 else 1.0,
                    **s,
                }
            )
            lines.append(
                f"| {key} | {solver.name} | "
                + " | ".join(row_cells(s))
                + " | "
                + " | ".join(paper_cells(paper[key][k]))
                + " |"
            )
            log.info("%s %s %s: %s", title, key, solver.name, row_cells(s))
    return "\n".join(lines)


def sweep(args, records):
    td = instances(args.num, args.seed, map_size=32, formation_size=9, num_agents=20)
    lines = [
        "### Trade-off sweep, 32 x 32, f = 9, M = 20 (Fig. 4, large)",
        "",
        "| solver | param | success | makespan | F_avg | MIX(0.5) | runtime s |",
        "|---|---|---|---|---|---|---|",
    ]
    solvers = [SPP(lam=lam, time_limit_s=args.time_limit) for lam in (0.1, 0.3, 0.5, 0.7, 0.9)]
    solvers += [SWARM(w=w, time_limit_s=args.time_limit) for w in (1.0, 1.2, 1.4, 1.6)]
    for solver in solvers:
        param = getattr(solver, "lam", None) if solver.name == "spp" else solver.w
        s = run(solver, td, args.workers)
        records.append({"group": "sweep", "solver": solver.name, "param": param, **s})
        lines.append(f"| {solver.name} | {param:g} | " + " | ".join(row_cells(s)) + " |")
        log.info("sweep %s %g: %s", solver.name, param, row_cells(s))
    return "\n".join(lines)


def jsa_front(args, records):
    n = min(args.num, args.jsa_num)
    td = instances(n, args.seed, map_size=20, formation_size=3, num_agents=3, density=0.15)
    lines = [
        f"### Small trade-off, 20 x 20, f = 3, M = 3, density 0.15 ({n} instances)",
        "",
        "| solver | param | success | makespan | F_avg | total dev. (M F_avg) | runtime s |",
        "|---|---|---|---|---|---|---|",
    ]
    solvers = [JSA(epsilon=round(1.0 + 0.1 * k, 1), time_limit_s=args.time_limit) for k in range(9)]
    solvers += [SWARM(w=w, time_limit_s=args.time_limit) for w in (1.0, 1.2, 1.4, 1.6)]
    solvers += [SPP(lam=lam, time_limit_s=args.time_limit) for lam in (0.1, 0.5, 0.9)]
    solvers += [SPP(lam=0.1, time_limit_s=args.time_limit, deviation="share")]
    for solver in solvers:
        param = {"jsa": "epsilon", "swarm": "w", "spp": "lam"}[solver.name]
        param = getattr(solver, param)
        name = solver.name + ("(share)" if getattr(solver, "deviation", "") == "share" else "")
        s = run(solver, td, args.workers)
        records.append({"group": "jsa", "solver": name, "param": param, **s})
        dev = None if s["F_avg"] is None else 3 * s["F_avg"]
        lines.append(
            f"| {name} | {param:g} | {fmt(s['success_rate'])} | "
            f"{fmt(s['makespan'])} | {fmt(s['F_avg'], 3)} | {fmt(dev)} | "
            f"{fmt(s['runtime_s'], 3)} |"
        )
        log.info("jsa-group %s %g: %s", solver.name, param, row_cells(s))
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--quick", action="store_true", help="10 instances per setting")
    p.add_argument("--num", type=int, default=None, help="instances per setting (100)")
    p.add_argument("--jsa-num", type=int, default=100, help="cap on JSA* instances")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    p.add_argument("--time-limit", type=float, default=300.0, help="s per instance (300)")
    p.add_argument("--groups", default="table2,table3,table4,sweep,jsa")
    p.add_argument("--json", default=None, help="also write the raw summaries here")
    p.add_argument("--md", default=None, help="also write the tables here, group by group")
    args = p.parse_args(argv)
    args.num = args.num or (10 if args.quick else 100)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", stream=sys.stderr)
    groups = [g.strip() for g in args.groups.split(",") if g.strip()]
    records: list[dict] = []
    out = [
        f"## Centralized baselines: {args.num} instances per setting, seed {args.seed}, "
        f"{args.workers} workers, {args.time_limit:g} s per instance",
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
        f"Python {platform.python_version()}. Means over successful instances.",
        "",
    ]
    t0 = time.perf_counter()

    def flush():
        if args.md:
            with open(args.md, "w") as fh:
                fh.write("\n".join(out) + "\n")
        if args.json:
            with open(args.json, "w") as fh:
                json.dump(records, fh, indent=1, default=str)

    if "table2" in groups:
        settings = [
            ((L, M), dict(map_size=L, num_agents=M)) for L in (32, 48, 64) for M in (10, 20, 30)
        ]
        out.append(
            table("Table II (f = 9)", "(L, M)", settings, PAPER_T2, args, records, formation_size=9)
        )
        out.append("")
        flush()
    if "table3" in groups:
        settings = [
            ((L, f), dict(map_size=L, formation_size=f)) for L in (32, 48, 64) for f in (7, 9, 11)
        ]
        out.append(
            table("Table III (M = 16)", "(L, f)", settings, PAPER_T3, args, records, num_agents=16)
        )
        out.append("")
        flush()
    if "table4" in groups:
        settings = [(M, dict(num_agents=M)) for M in (10, 15, 20, 25, 30, 35, 40)]
        out.append(
            table(
                "Table IV (dynamic, 32 x 32, f = 9, switch at 30)",
                "M",
                settings,
                PAPER_T4,
                args,
                records,
                map_size=32,
                formation_size=9,
                dynamic=True,
                switch_step=30,
            )
        )
        out.append("")
        flush()
    if "sweep" in groups:
        out.append(sweep(args, records))
        out.append("")
        flush()
    if "jsa" in groups:
        out.append(jsa_front(args, records))
        out.append("")
    out.append(f"Total wall time: {time.perf_counter() - t0:.0f} s.")
    flush()
    sys.stdout.write("\n".join(out) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
