"""The MFC-EQ paper's evaluation (Tables I-IV, Fig. 4) with our MFC-EQ policy and baselines.

Every instance set is written by ``maif generate`` (seeded, DESIGN §1 protocol) into a cache
directory and read back with :func:`maif.data.load_instances`; every solver is built by
:func:`maif.evaluation.solvers.make_solver` and run by :func:`maif.evaluation.runner.run_solver`,
so each plan is validated and scored exactly as ``maif evaluate`` does. The learned policy
(``mfceq``) plans a whole set in one batched rollout of its Boltzmann policy (beta 50; its
``solve_set``; the runtime per instance is the batch wall time over the batch size), the
planners (``spp``, ``swarm``, ``jsa``) plan instance by instance in ``--workers`` processes.

Each group writes ``paper_<group>.md`` (a markdown table with the paper's numbers beside ours,
the command line and the machine at the top) and ``paper_<group>.png`` into ``--out``. Means
(makespan, F_avg, MIX, runtime) are over the successful instances of a row, the success rate is
over all of them; ``-`` marks a row without any success.

Groups (``--groups``, comma-separated, default all):

- ``table1``: MFC-EQ at omega(lam), lam in {0.1, 0.3, 0.5, 0.7, 0.9}, on 48 x 48, f = 9, M = 16,
  scored by MIX(0.1) ... MIX(0.9); the minimum of each MIX column is bold and the report says
  whether MIX(lam) is minimised by the matching preference (paper Table I).
- ``table2``: L in {32, 48, 64} x M in {10, 20, 30}, f = 9 (the paper does not state f for
  Table II; see ``benchmarks/results/planners.md``): MFC-EQ (lam 0.5), SPP (lam 0.5),
  SWARM (w 1.0). On every setting of Tables II-IV and the ``movingai`` group also three rows
  beyond the paper (issue 15), the same policy through execution-time rules that need no
  training: "MFC-EQ + CS-PIBT shield" (``solver.shield=pibt``, :mod:`maif.solvers.shield`),
  "MFC-EQ + stall escape" (``solver.escape=3``, :mod:`maif.solvers.escape`) and both; each a
  row of its own beside the pure policy's, which it never replaces; the paper has no numbers
  for them.
- ``table3``: L in {32, 48, 64} x f in {7, 9, 11}, M = 16, same solvers. Its (48, 9) set is
  the set of ``table1`` (same generator arguments, same cache entry), as in the paper, whose
  Table I row omega(0.5) equals its Table III row (48, 9).
- ``table4``: dynamic formation on 32 x 32, f = 9, M in {10, 15, ..., 40}, goals switch at
  t = 30 (``maif generate --dynamic --switch-step 30``), same solvers.
- ``fig4_small``: trade-off on 20 x 20, f = 3, M = 3, density 0.15: MFC-EQ lam in
  {0.1, 0.2, ..., 0.9}, SPP lam in {0.1, 0.3, ..., 0.9}, SWARM w in {1.0, 1.1, ..., 1.6},
  JSA* eps in {1.0, 1.1, ..., 1.8}; at most ``--jsa-num`` instances (all solvers of this
  setting use the same ones, so their points are comparable).
- ``fig4_large``: the same on 32 x 32, f = 9, M = 20, without JSA*.
- ``fig4``: both.
- ``movingai`` (beyond the paper; issue 15): scattered starts and arbitrary goal formations as
  in the MovingAI MAPF benchmark's ``random-32-32-10`` with 10 agents per instance: MFC-EQ
  (lam 0.5), SPP (lam 0.5) and SWARM (w 1.0) on 32 x 32, density 0.1, M = 10 instances of
  ``maif generate layout=scattered`` (starts and goals uniform over the free cells, each goal
  reachable from its start; the goal shape is the formation, so F(0) > 0), against the
  target MFC-EQ success >= 0.75. ``--movingai-map FILE --movingai-scen FILE ...`` evaluates the
  real benchmark files instead (one instance per scenario file, its first 10 agents, the
  MovingAI convention; ``maif.data.load_movingai``). The original ``random-32-32-10.map`` is not
  in this repository (``benchmarks/README.md``, "Scattered starts and goal formations").

The fig4 plots show makespan (x) against F_avg (y), one mean point per parameter value and one
series per solver; the paper gives Fig. 4 only as a plot, so there are no paper numbers beside
those. ``--sweep SOLVER=V1,V2,...`` replaces a solver's parameter values in the fig4 groups
(``--sweep jsa=`` drops it; ``jsa`` only runs in ``fig4_small``).

The paper's numbers (``PAPER_T1`` ... ``PAPER_T4``) were transcribed from the LaTeX source of
the paper by a parser of its ``tabular`` rows (``\\textbf`` and ``\\multicolumn`` stripped);
the SPP / SWARM columns agree with ``benchmarks/planners.py`` (checked by the test). Instance
sets of ``maif generate`` equal those of ``benchmarks/planners.py`` for the same seed and size.

Time limits: ``--time-limit`` (planners, per instance; the paper: 300 s) and
``--mfceq-time-limit`` (the paper: 30 s; it is passed to the MFC-EQ solver, whose rollout is
bounded by its 256 steps instead).

``--quick`` runs 10 instances per setting (5 for the small trade-off setting, JSA* being slow)
with a 60 s planner limit (SWARM needs ~100 s for the 10 instances of Table IV's M = 40 row
under it). Measured on one core of the 2-core workspace (``taskset -c 1``, 1 worker, a training
run on the other core), group by group with a random-initialised model of the ``default``
experiment (every MFC-EQ episode then runs the full 256 steps, the slowest case): table1 10 s,
table2 84 s, table3 28 s, table4 156 s, fig4_small 157 s (JSA* 143 s of it), fig4_large 25 s,
plus about 5 s per instance set for ``maif generate`` on a cold cache (27 sets, ~2 min): about
10 minutes in all, under 12 with the larger ``paper`` model (its rollouts are ~2x slower).
The ``movingai`` group was measured apart, on the loaded machine (``nice -n 19``, 1 worker,
training jobs on both cores) with the shipped model and 3 instances: 25 s of solving (SPP
4.5 s per instance, SWARM 0.7 s, MFC-EQ 9 s for the batch), so about a minute for ``--quick``.
Two workers on two free cores shorten the planner part. With the escape rows (eleventh
session; the AMD EPYC, one core, the other running other evaluations; the shipped model; cold
instance and results caches): 759 s in all (table1 13 s, table2 198 s, table3 82 s, table4
275 s, fig4_small 166 s, fig4_large 13 s, movingai 8 s); the two escape rows of a setting cost
1-4 s of it (measured before the shield row went onto every setting: 23 more such rows).

Results cache (``--results-cache DIR``, default ``benchmarks/.cache/results``, git-ignored):
every row (one solver at one parameter value on one instance set) is written there as one JSON
file as soon as it finishes (a temporary file renamed into place), and a later run that asks for
the same row loads it instead of computing it (logged as ``cached: ... measured TIME``). A row's
key is everything its result depends on: the solver and its options as passed to ``make_solver``
(the parameter, the time limit: ``--time-limit`` for the planners, ``--mfceq-time-limit`` for
MFC-EQ; for MFC-EQ also the device, the option the value goes to, which ``--mfceq-option``
picks, the shield and the escape, and the SHA-256 of the checkpoint file, not its path), the
instance set's cache name (its size, so ``--jsa-num``'s cap, and seed) with the SHA-256 of its
content (a regenerated or different set never hits), and the SHA-256 of the ``maif`` sources
that compute the row (``PLANNER_SOURCES``; ``MFCEQ_SOURCES`` for MFC-EQ). So the planner rows,
nearly all of a full run's time, are computed once and survive a new checkpoint, whose own rows
alone are computed, and a run killed midway resumes at the row it was on. ``--workers``, the
machine and its load are not in the key: a cached row's numbers, runtimes and timeouts are those
of the run that measured it; its file records when (ISO time), on which machine, with which maif
revision and how many workers, and each ``paper_<group>.md`` lists its cached rows with that
origin below its table (a run that computes every row writes the files as before). A file that
cannot be read or does not fit its row is reported (a warning naming the file) and recomputed,
never used. ``--no-results-cache`` computes every row and neither reads nor writes the cache;
deleting the directory empties it. In ``--json`` a loaded row carries ``cached`` (its file and
origin), a computed one ``stored`` (the same for the file it was written to).
``--import-results JSON...`` offers the rows of such dumps to an empty or partial cache: a row
whose key's file a dump names is taken from it (and written to the cache with its origin), so
the committed planner rows of ``benchmarks/results/full/raw_*.json`` serve a new checkpoint on
a fresh machine while their sources and instance sets are unchanged (anything else misses).

Usage::

    python benchmarks/paper_tables.py --quick --checkpoint runs/paper/checkpoints/last.pt
    python benchmarks/paper_tables.py                         # 100 instances, packaged model
    python benchmarks/paper_tables.py --groups table1,fig4 --workers 2 --json raw.json
    python benchmarks/paper_tables.py --groups fig4_small --num 4 \\
        --sweep mfceq=0.1,0.9 --sweep jsa=1.0 --out /tmp/tables

Without ``--checkpoint`` the model shipped in the package (``maif/checkpoints/mfceq.pt``) is
used; the script stops with a message when neither exists. A checkpoint is a ``maif train``
checkpoint file or run directory (``checkpoints/last.pt`` inside it).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import os
import platform
import re
import shlex
import shutil
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from datetime import datetime
from pathlib import Path

__all__ = ["GROUPS", "Setting", "instance_set", "main"]

log = logging.getLogger("benchmarks.paper_tables")

REPO = Path(__file__).resolve().parents[1]
DEFAULT_OUT = REPO / "benchmarks" / "results"
DEFAULT_CACHE = REPO / "benchmarks" / ".cache" / "instances"

# ---------------------------------------------------------------------------------------------
# The paper's numbers (MFC-EQ paper, Sec. V). Table I: lam -> (makespan, F_avg, MIX(0.1), MIX(0.3),
# MIX(0.5), MIX(0.7), MIX(0.9)); the paper gives no success rate there. Tables II-IV:
# key -> solver -> (success, makespan, F_avg, MIX(0.5)).
# ---------------------------------------------------------------------------------------------
PAPER_T1 = {
    0.1: (106.33, 14.67, 23.84, 42.17, 60.50, 78.83, 97.16),
    0.3: (101.14, 15.37, 23.95, 41.10, 58.26, 75.41, 92.56),
    0.5: (98.64, 16.84, 25.02, 41.38, 57.74, 74.10, 90.46),
    0.7: (96.74, 19.16, 26.92, 42.43, 57.95, 73.47, 88.98),
    0.9: (96.42, 21.75, 29.22, 44.15, 59.09, 74.02, 88.95),
}
PAPER_T2 = {
    (32, 10): {
        "mfceq": (1.00, 60.24, 4.35, 32.30),
        "spp": (1.00, 48.30, 29.79, 39.05),
        "swarm": (1.00, 59.32, 6.07, 32.70),
    },
    (32, 20): {
        "mfceq": (0.99, 60.38, 10.04, 35.21),
        "spp": (1.00, 49.03, 32.42, 40.73),
        "swarm": (0.99, 63.17, 12.38, 37.78),
    },
    (32, 30): {
        "mfceq": (0.90, 54.59, 20.32, 37.46),
        "spp": (0.79, 51.54, 42.25, 46.90),
        "swarm": (0.96, 59.09, 20.64, 39.87),
    },
    (48, 10): {
        "mfceq": (0.99, 88.07, 11.05, 49.56),
        "spp": (1.00, 80.44, 53.91, 67.18),
        "swarm": (0.99, 98.10, 8.18, 53.14),
    },
    (48, 20): {
        "mfceq": (0.96, 104.28, 21.49, 62.89),
        "spp": (0.95, 82.07, 70.44, 76.26),
        "swarm": (0.99, 108.84, 23.70, 66.27),
    },
    (48, 30): {
        "mfceq": (0.88, 107.42, 37.18, 72.30),
        "spp": (0.74, 84.92, 96.04, 90.48),
        "swarm": (0.94, 101.52, 36.30, 68.91),
    },
    (64, 10): {
        "mfceq": (0.99, 137.14, 16.43, 76.79),
        "spp": (1.00, 113.38, 97.92, 105.65),
        "swarm": (0.99, 144.54, 15.00, 79.77),
    },
    (64, 20): {
        "mfceq": (0.93, 141.26, 28.34, 84.80),
        "spp": (1.00, 114.56, 113.52, 114.04),
        "swarm": (0.97, 156.03, 33.24, 94.64),
    },
    (64, 30): {
        "mfceq": (0.90, 145.51, 61.43, 103.47),
        "spp": (0.22, 115.59, 107.64, 111.62),
        "swarm": (0.98, 142.65, 57.31, 99.98),
    },
}
PAPER_T3 = {
    (32, 7): {
        "mfceq": (0.97, 68.30, 9.06, 38.68),
        "spp": (0.94, 53.81, 44.66, 49.24),
        "swarm": (1.00, 66.40, 12.37, 39.39),
    },
    (32, 9): {
        "mfceq": (1.00, 67.33, 8.72, 38.03),
        "spp": (1.00, 48.56, 29.34, 38.95),
        "swarm": (1.00, 63.20, 9.10, 36.15),
    },
    (32, 11): {
        "mfceq": (1.00, 55.12, 8.32, 31.72),
        "spp": (1.00, 44.18, 20.80, 32.49),
        "swarm": (1.00, 57.75, 7.03, 32.39),
    },
    (48, 7): {
        "mfceq": (0.87, 107.37, 22.40, 64.89),
        "spp": (0.98, 86.26, 82.85, 84.56),
        "swarm": (1.00, 110.94, 19.84, 65.39),
    },
    (48, 9): {
        "mfceq": (0.93, 98.64, 16.84, 57.74),
        "spp": (0.93, 81.49, 65.74, 73.62),
        "swarm": (0.96, 109.67, 21.03, 65.35),
    },
    (48, 11): {
        "mfceq": (1.00, 97.26, 14.08, 55.67),
        "spp": (1.00, 77.06, 60.65, 68.86),
        "swarm": (1.00, 105.06, 15.12, 60.09),
    },
    (64, 7): {
        "mfceq": (0.96, 138.84, 55.42, 97.13),
        "spp": (0.87, 118.64, 115.38, 117.01),
        "swarm": (0.99, 155.36, 31.07, 93.22),
    },
    (64, 9): {
        "mfceq": (0.96, 133.92, 33.20, 83.56),
        "spp": (1.00, 113.87, 108.57, 111.22),
        "swarm": (1.00, 153.33, 25.95, 89.64),
    },
    (64, 11): {
        "mfceq": (1.00, 131.08, 27.75, 79.42),
        "spp": (1.00, 109.43, 97.68, 103.56),
        "swarm": (0.95, 149.61, 23.02, 86.32),
    },
}
PAPER_T4 = {
    10: {
        "mfceq": (0.96, 56.33, 104.61, 80.47),
        "spp": (1.00, 48.19, 127.90, 88.05),
        "swarm": (0.98, 59.00, 172.40, 115.70),
    },
    15: {
        "mfceq": (1.00, 57.56, 114.33, 85.95),
        "spp": (1.00, 48.29, 132.71, 90.50),
        "swarm": (1.00, 63.85, 210.82, 137.34),
    },
    20: {
        "mfceq": (1.00, 59.07, 118.42, 88.75),
        "spp": (0.97, 49.64, 141.18, 95.41),
        "swarm": (1.00, 63.60, 208.28, 135.94),
    },
    25: {
        "mfceq": (1.00, 61.29, 123.20, 92.25),
        "spp": (0.72, 50.56, 149.61, 100.09),
        "swarm": (1.00, 62.58, 204.33, 133.46),
    },
    30: {
        "mfceq": (0.93, 62.50, 129.74, 96.12),
        "spp": (0.90, 50.00, 146.82, 98.41),
        "swarm": (0.98, 59.31, 187.08, 123.20),
    },
    35: {
        "mfceq": (0.87, 64.71, 133.07, 98.89),
        "spp": (0.48, 51.75, 163.40, 107.58),
        "swarm": (0.94, 57.87, 189.64, 123.76),
    },
    40: {
        "mfceq": (0.74, 65.29, 137.33, 101.31),
        "spp": (0.25, 52.68, 168.64, 110.66),
        "swarm": (0.81, 54.12, 165.05, 109.59),
    },
}

MIX_LAMBDAS = (0.1, 0.3, 0.5, 0.7, 0.9)
#: solver -> the option its parameter is passed as
PARAM = {"mfceq": "preference", "spp": "lam", "swarm": "w", "jsa": "epsilon"}
LABEL = {"mfceq": "MFC-EQ", "spp": "SPP", "swarm": "SWARM", "jsa": "JSA*"}
PARAM_LABEL = {"mfceq": "lam", "spp": "lam", "swarm": "w", "jsa": "eps"}
#: Tables II-IV: one parameter per solver (paper Sec. V-D)
TABLE_SOLVERS = (("mfceq", 0.5), ("spp", 0.5), ("swarm", 1.0))
COLORS = {"mfceq": "tab:red", "spp": "tab:blue", "swarm": "tab:green", "jsa": "tab:purple"}
#: The groups with the extra MFC-EQ rows (issue 15, optional: execution-time rules on the same
#: policy), on every one of their settings. A row's key names it in the records and the plot;
#: none is ever the ``mfceq`` row.
EXTRA_GROUPS = ("table2", "table3", "table4", "movingai")
#: The MFC-EQ policy through the CS-PIBT collision shield; with the stall escape
#: (:mod:`maif.solvers.escape`, patience 3, beta 2); with both (the escape's draws are each
#: escaping agent's first choice, the shield removes the collisions).
SHIELD_ROW, ESCAPE_ROW, ESCAPE_SHIELD_ROW = "mfceq_shield", "mfceq_escape", "mfceq_escape_shield"
SHIELD_OPTIONS = {"shield": "pibt"}
ESCAPE_OPTIONS = {"escape": 3}
#: The extra MFC-EQ rows of :data:`EXTRA_GROUPS` in their order after the pure policy's:
#: ``(row, solver options)``.
EXTRA_ROWS = (
    (SHIELD_ROW, SHIELD_OPTIONS),
    (ESCAPE_ROW, ESCAPE_OPTIONS),
    (ESCAPE_SHIELD_ROW, {**ESCAPE_OPTIONS, **SHIELD_OPTIONS}),
)
for _row, _label, _color in (
    (SHIELD_ROW, "MFC-EQ + CS-PIBT shield", "tab:orange"),
    (ESCAPE_ROW, "MFC-EQ + stall escape", "tab:brown"),
    (ESCAPE_SHIELD_ROW, "MFC-EQ + stall escape + CS-PIBT shield", "tab:pink"),
):
    LABEL[_row], PARAM_LABEL[_row], COLORS[_row] = _label, PARAM_LABEL["mfceq"], _color


def _steps(lo: float, hi: float, step: float) -> tuple[float, ...]:
    n = round((hi - lo) / step)
    return tuple(round(lo + k * step, 2) for k in range(n + 1))


#: Fig. 4 sweeps: group -> solver -> parameter values
SWEEPS: dict[str, dict[str, tuple[float, ...]]] = {
    "fig4_small": {
        "mfceq": _steps(0.1, 0.9, 0.1),
        "spp": MIX_LAMBDAS,
        "swarm": _steps(1.0, 1.6, 0.1),
        "jsa": _steps(1.0, 1.8, 0.1),
    },
    "fig4_large": {
        "mfceq": _steps(0.1, 0.9, 0.1),
        "spp": MIX_LAMBDAS,
        "swarm": _steps(1.0, 1.6, 0.1),
    },
}

GROUPS = ("table1", "table2", "table3", "table4", "fig4_small", "fig4_large", "movingai")
ALIASES = {"all": GROUPS, "fig4": ("fig4_small", "fig4_large")}


@dataclass(frozen=True)
class Setting:
    """The ``maif generate`` arguments of one instance set (``formation_size=None`` with
    ``layout="scattered"``).

    Example:
        >>> Setting(32, 9, 10, dynamic=True).cache_name(num=10, seed=0)
        'L32_f9_M10_d0.1_switch30_n10_s0'
        >>> Setting(32, None, 10, layout="scattered").cache_name(num=10, seed=0)
        'L32_scattered_M10_d0.1_n10_s0'
    """

    map_size: int
    formation_size: int | None
    num_agents: int
    density: float = 0.1
    dynamic: bool = False
    switch_step: int = 30
    layout: str = "paper"

    def cache_name(self, num: int, seed: int) -> str:
        dyn = f"_switch{self.switch_step}" if self.dynamic else ""
        shape = "scattered" if self.layout == "scattered" else f"f{self.formation_size}"
        return f"L{self.map_size}_{shape}_M{self.num_agents}_d{self.density:g}{dyn}_n{num}_s{seed}"

    def generate_args(self, num: int, seed: int, out: Path) -> list[str]:
        shape = (
            ["--layout=scattered"]
            if self.layout == "scattered"
            else [f"--formation-size={self.formation_size}"]
        )
        args = [
            "generate",
            f"--map-size={self.map_size}",
            *shape,
            f"--agents={self.num_agents}",
            f"--num={num}",
            f"--density={self.density:g}",
            f"--seed={seed}",
        ]
        if self.dynamic:
            args += ["--dynamic", f"--switch-step={self.switch_step}"]
        return [*args, f"--out={out}"]

    def describe(self) -> str:
        shape = (
            "scattered starts and goals"
            if self.layout == "scattered"
            else f"f = {self.formation_size}"
        )
        s = f"{self.map_size} x {self.map_size}, {shape}, M = {self.num_agents}"
        if self.density != 0.1:
            s += f", density {self.density:g}"
        if self.dynamic:
            s += f", formation switch at t = {self.switch_step}"
        return s


def instance_set(setting: Setting, num: int, seed: int, cache: Path):
    """The instance set of ``setting``: from the cache, else written there by ``maif generate``.

    The command runs in a subprocess (``python -m maif.cli generate ...``, the ``maif`` entry
    point) into a temporary directory that is renamed when complete, so an interrupted run never
    leaves a partial set behind.
    """
    from maif.data import load_instances

    path = Path(cache) / setting.cache_name(num, seed)
    if path.is_dir():
        try:
            td = load_instances(path)
        except ValueError as err:
            log.warning("cached set %s is unreadable (%s); regenerating", path, err)
        else:
            if tuple(td["starts"].shape[:2]) == (num, setting.num_agents):
                return td
            log.warning("cached set %s has the wrong shape; regenerating", path)
    tmp = path.with_name(f"{path.name}.tmp{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.parent.mkdir(parents=True, exist_ok=True)
    cmd = [sys.executable, "-m", "maif.cli", *setting.generate_args(num, seed, tmp)]
    log.info("generating %s: maif %s", path.name, shlex.join(cmd[3:]))
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        shutil.rmtree(tmp, ignore_errors=True)
        raise RuntimeError(f"{shlex.join(cmd)} failed ({proc.returncode}):\n{proc.stderr}")
    shutil.rmtree(path, ignore_errors=True)
    os.replace(tmp, path)
    return load_instances(path)


# ------------------------------------------------------------------------------ results cache

#: Where :class:`ResultsCache` keeps its rows by default (``--results-cache``).
DEFAULT_RESULTS_CACHE = REPO / "benchmarks" / ".cache" / "results"
#: Bumped whenever the layout of a cache file changes (older files then miss).
RESULTS_CACHE_FORMAT = 1
#: The ``maif`` sources (packages, searched recursively, or files; relative to the package)
#: whose code computes a planner row: the planners, the plan protocol, plan validation and the
#: grid graph, the runner and the metrics (``data/solutions.py`` holds a row's columns).
PLANNER_SOURCES = (
    "planners",
    "solvers/protocol.py",
    "solvers/validate.py",
    "solvers/graph.py",
    "evaluation",
    "metrics.py",
    "data/solutions.py",
)
#: The same for an MFC-EQ row: the learned solver with its rollout and shield (all of
#: ``maif.solvers``), the network (``maif.modules``), the environment (``maif.envs``), the
#: runner and the metrics, and the trainer files that rebuild the network from a checkpoint and
#: pick ``mix_lambda``'s network preference.
MFCEQ_SOURCES = (
    "solvers",
    "modules",
    "envs",
    "evaluation",
    "metrics.py",
    "data/solutions.py",
    "trainers/builders.py",
    "trainers/calibration.py",
    "trainers/checkpoint.py",
    "trainers/config.py",
)
#: solver -> the sources of its rows (:data:`PLANNER_SOURCES` for the others)
ROW_SOURCES = {"mfceq": MFCEQ_SOURCES}


def source_digest(parts: tuple[str, ...], root: Path | None = None) -> str:
    """SHA-256 over the package-relative names and bytes of the ``.py`` files of ``parts``.

    Args:
        parts: packages (their ``.py`` files, recursively) or files, relative to ``root``.
        root: the package directory (default: the imported ``maif``).

    Raises:
        ValueError: a part that is neither a directory nor a file under ``root``.

    Example:
        >>> source_digest(("metrics.py",)) == source_digest(("metrics.py",))
        True
        >>> source_digest(("metrics.py",)) == source_digest(("metrics.py", "planners"))
        False
    """
    if root is None:
        import maif

        root = Path(maif.__file__).resolve().parent
    files: set[Path] = set()
    for part in parts:
        path = root / part
        if path.is_dir():
            files.update(path.rglob("*.py"))
        elif path.is_file():
            files.add(path)
        else:
            raise ValueError(f"source {part!r} is neither a package nor a file under {root}")
    h = hashlib.sha256()
    for path in sorted(files):
        data = path.read_bytes()
        h.update(f"{path.relative_to(root).as_posix()}:{len(data)};".encode())
        h.update(data)
    return h.hexdigest()


def file_sha256(path: str | Path) -> str:
    """The SHA-256 of a file's bytes (a checkpoint's, in a results cache key)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


class ResultsCache:
    """The per-row results of :func:`evaluate`, one JSON file per row in ``directory``.

    A row's key (:meth:`key`) holds everything its result depends on: the solver, its options
    as passed to ``make_solver`` (time limit included; a checkpoint by its SHA-256, not its
    path), the instance set's name, size and content hash, and the hash of the ``maif``
    sources that compute it (:data:`PLANNER_SOURCES`, :data:`MFCEQ_SOURCES`). A file holds the
    key, the per-instance metric rows, the status counts, the wall time, and where and when it
    was measured (``origin`` plus the time); :meth:`load` returns it only when all of that is
    well formed and the key matches, else it warns, naming the file, and returns ``None``.
    :meth:`store` writes atomically (a temporary file renamed into place).

    Args:
        directory: the cache directory (made on the first :meth:`store`).
        origin: what :meth:`store` records beside the time: ``machine``, ``revision`` (of
            maif), ``workers`` and ``command``.

    Example:
        >>> import tempfile
        >>> from maif.envs.grid import parse_map
        >>> from maif.data import make_instance_set
        >>> from maif.data.solutions import METRIC_COLUMNS
        >>> tmp = tempfile.TemporaryDirectory()
        >>> origin = {"machine": "box", "revision": "abc", "workers": 1, "command": "cmd"}
        >>> cache = ResultsCache(tmp.name, origin)
        >>> td = make_instance_set(**parse_map("a.A"))
        >>> key = cache.key("swarm", {"w": 1.0, "time_limit_s": 60.0}, td, "tiny")
        >>> cache.load(key) is None
        True
        >>> row = {c: 1.0 for c in METRIC_COLUMNS}
        >>> path = cache.store(key, {"rows": [row], "statuses": {"solved": 1}, "wall_s": 0.1})
        >>> entry = cache.load(key)
        >>> entry["result"]["statuses"], entry["measured"]["machine"]
        ({'solved': 1}, 'box')
        >>> cache.load(cache.key("swarm", {"w": 1.0, "time_limit_s": 30.0}, td, "tiny")) is None
        True
        >>> tmp.cleanup()
    """

    def __init__(self, directory: str | Path, origin: dict) -> None:
        self.directory = Path(directory)
        self.origin = dict(origin)
        self._sources: dict[tuple[str, ...], str] = {}
        #: results cache file name -> (an imported record, where it was measured, its dump)
        self._imported: dict[str, tuple[dict, dict, str]] = {}

    def import_records(self, records: list, source: str) -> int:
        """Offer the rows of an earlier ``--json`` dump (``source`` names it in messages) to
        :meth:`load`; returns how many rows name a results cache file.

        A record names its file under ``cached`` (a row loaded from the cache) or ``stored``
        (a row computed and written there). The file's name holds the hash of the row's key,
        so a row this run asks for and finds nowhere in ``directory`` is taken from the dump
        when its key's file has that name, and then written to ``directory`` with the origin
        it was measured with (time, machine, revision), like any cached row. The planner rows
        of a committed full run thus serve a new checkpoint on a machine with no cache, as
        long as their sources (:data:`PLANNER_SOURCES`) and instance sets are unchanged:
        those are in the key, so anything else misses.

        Raises:
            ValueError: ``records`` is not a list of objects.
        """
        if not isinstance(records, list) or not all(isinstance(r, dict) for r in records):
            raise ValueError(f"{source}: not a list of row records (a paper_tables --json dump)")
        n = 0
        for record in records:
            origin = record.get("cached") or record.get("stored")
            if isinstance(origin, dict) and isinstance(origin.get("file"), str):
                measured = {k: v for k, v in origin.items() if k != "file"}
                self._imported[Path(origin["file"]).name] = (record, measured, source)
                n += 1
        return n

    def origin_now(self) -> dict:
        """The ``measured`` field of a row computed now: the time and :attr:`origin`."""
        measured = {"time": datetime.now().astimezone().isoformat(timespec="seconds")}
        return {**measured, **self.origin}

    def key(self, name: str, opts: dict, td, set_name: str) -> dict:
        """The key of solver ``name`` with options ``opts`` on the set ``td`` named
        ``set_name``, as a file holds it (JSON values)."""
        from maif.evaluation.journal import instance_set_digest

        options = dict(opts)
        if options.get("checkpoint") is not None:
            options["checkpoint"] = "sha256:" + file_sha256(options["checkpoint"])
        parts = ROW_SOURCES.get(name, PLANNER_SOURCES)
        if parts not in self._sources:
            self._sources[parts] = source_digest(parts)
        key = {
            "format": RESULTS_CACHE_FORMAT,
            "solver": name,
            "options": options,
            "instances": {
                "name": set_name,
                "num": int(td.batch_size[0]),
                "sha256": instance_set_digest(td),
            },
            "sources": {"files": list(parts), "sha256": self._sources[parts]},
        }
        return json.loads(json.dumps(key))

    def path(self, key: dict) -> Path:
        """The file of ``key``: ``<solver>_<set name>_<hash of the key>.json``."""
        digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()
        stem = re.sub(r"[^A-Za-z0-9_.=-]", "_", f"{key['solver']}_{key['instances']['name']}")
        return self.directory / f"{stem}_{digest[:16]}.json"

    def load(self, key: dict) -> dict | None:
        """The entry stored under ``key`` (``key``, ``measured``, ``result``), or ``None`` when
        there is none or it is unusable (then with a warning naming the file)."""
        path = self.path(key)
        if not path.exists():
            return self._load_imported(key, path)
        try:
            entry = json.loads(path.read_text())
        except (OSError, ValueError) as err:
            problem = f"{type(err).__name__}: {err}"
        else:
            problem = _entry_problem(entry, key)
        if problem is not None:
            log.warning(
                "results cache file %s is unusable (%s); recomputing its row", path, problem
            )
            return None
        return entry

    def _load_imported(self, key: dict, path: Path) -> dict | None:
        """The entry of ``key`` (cache file ``path``) made from an imported record
        (:meth:`import_records`), written to the cache; ``None`` when none is named for it or it
        does not fit (with a warning)."""
        if path.name not in self._imported:
            return None
        record, measured, source = self._imported[path.name]
        summary = record.get("summary") if isinstance(record.get("summary"), dict) else {}
        result = {
            "rows": record.get("rows"),
            "statuses": summary.get("statuses"),
            "wall_s": summary.get("wall_s"),
        }
        if record.get("network_preference") is not None:
            result["network_preference"] = record["network_preference"]
        entry = {"format": RESULTS_CACHE_FORMAT, "key": key, "measured": measured, "result": result}
        problem = _entry_problem(entry, key)
        if problem is None and record.get("solver") != key["solver"]:
            problem = f"its solver is {record.get('solver')!r}, not {key['solver']!r}"
        if problem is not None:
            log.warning("%s: the row for %s is unusable (%s); computing it", source, path, problem)
            return None
        self.store(key, result, measured)
        log.info("imported from %s: %s", source, path.name)
        return entry

    def store(self, key: dict, result: dict, measured: dict | None = None) -> Path:
        """Write ``result`` (``rows``, ``statuses``, ``wall_s``, optionally
        ``network_preference``) under ``key`` with ``measured`` (default :meth:`origin_now`:
        the time and the origin); returns the file."""
        entry = {
            "format": RESULTS_CACHE_FORMAT,
            "key": key,
            "measured": measured if measured is not None else self.origin_now(),
            "result": result,
        }
        path = self.path(key)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
        tmp.write_text(json.dumps(entry, indent=1))
        os.replace(tmp, path)
        return path


def _is_number(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def _entry_problem(entry, key: dict) -> str | None:
    """What is wrong with a results cache entry read back for ``key`` (``None``: nothing)."""
    from maif.data.solutions import METRIC_COLUMNS

    if not isinstance(entry, dict):
        return "not a JSON object"
    if entry.get("format") != RESULTS_CACHE_FORMAT:
        return f"format {entry.get('format')!r}, expected {RESULTS_CACHE_FORMAT}"
    if entry.get("key") != key:
        return "its key is not the key of the row it is named for"
    measured, result = entry.get("measured"), entry.get("result")
    if not isinstance(measured, dict) or not all(
        isinstance(measured.get(k), str) for k in ("time", "machine", "revision")
    ):
        return "no 'measured' time, machine and revision"
    if not isinstance(result, dict):
        return "no 'result' object"
    rows, statuses, num = result.get("rows"), result.get("statuses"), key["instances"]["num"]
    if not isinstance(rows, list) or len(rows) != num:
        return f"'rows' is not a list of {num} per-instance rows"
    for n, row in enumerate(rows):
        if not isinstance(row, dict) or not all(_is_number(row.get(c)) for c in METRIC_COLUMNS):
            return f"row {n} lacks a number in one of the columns {list(METRIC_COLUMNS)}"
    if (
        not isinstance(statuses, dict)
        or not all(isinstance(v, int) and v >= 0 for v in statuses.values())
        or sum(statuses.values()) != num
    ):
        return f"'statuses' does not count the {num} instances"
    if not _is_number(result.get("wall_s")):
        return "no number 'wall_s'"
    pref = result.get("network_preference")
    if pref is not None and not _is_number(pref):
        return f"'network_preference' {pref!r} is not a number"
    return None


# ------------------------------------------------------------------------------ evaluation


def row_record(
    name: str,
    param: float,
    rows: list[dict],
    statuses: dict,
    wall_s: float,
    option: str | None = None,
    extra: dict | None = None,
    network_preference: float | None = None,
) -> dict:
    """The record of one row (solver, param, summary with CIs, per-instance rows, ...), from
    its per-instance rows: the same for a computed row and one loaded from the cache."""
    from maif.data.solutions import summarize

    summary = summarize(rows)
    summary["statuses"] = dict(statuses)
    summary["wall_s"] = wall_s
    summary["ci"] = confidence_intervals(rows)
    out = {"solver": name, "param": param, "summary": summary, "rows": rows}
    if option is not None:
        out["option"] = option
        out["network_preference"] = network_preference
    if extra:
        out["solver_options"] = dict(extra)
    return out


def _log_row(record: dict, extra: dict | None, prefix: str = "", suffix: str = "") -> None:
    summary = record["summary"]
    log.info(
        "%s%s%s %s=%g on %d: success %.2f, makespan %s, F_avg %s (%.1f s)%s",
        prefix,
        record["solver"],
        "".join(f" {k}={v}" for k, v in (extra or {}).items()),
        PARAM_LABEL[record["solver"]],
        record["param"],
        summary["num_instances"],
        summary["success_rate"],
        fmt(summary["makespan"]),
        fmt(summary["F_avg"]),
        summary["wall_s"],
        suffix,
    )


def network_preference(solver, td) -> float | None:
    """The network preference a learned solver runs a set at (one per set: per-layout tables
    pick by the instances' start layout, and a table's set is of one layout); ``None`` where
    the set's instances run at different ones.

    Example:
        >>> from maif.envs import InstanceGenerator
        >>> from maif.solvers.learned import MFCEQSolver
        >>> network_preference(MFCEQSolver(preference=0.8), InstanceGenerator(8, 2, 2).sample(2))
        0.8
    """
    lams = set(solver.network_preferences(td))
    return lams.pop() if len(lams) == 1 else None


def evaluate(
    name: str,
    param: float,
    td,
    args,
    option: str | None = None,
    extra: dict | None = None,
    set_name: str | None = None,
) -> dict:
    """Run one solver at one parameter value on a set; the summary plus the per-instance rows.

    ``option`` names the solver option the value goes to (default :data:`PARAM`'s; Table I
    also runs MFC-EQ with ``mix_lambda``); ``extra`` holds further solver options (the
    shielded row's ``shield``), kept in the record as ``solver_options``.

    With a :class:`ResultsCache` in ``args.row_cache`` (``set_name`` then names the set ``td``
    in its key), a row stored there is loaded instead of computed, and its record carries
    ``cached`` (the file and where and when the row was measured); a computed row is stored.

    Raises:
        ValueError: a results cache without ``set_name``.
    """
    from maif.evaluation.runner import run_solver
    from maif.evaluation.solvers import make_solver

    opts = {option or PARAM[name]: param, **(extra or {})}
    if name == "mfceq":
        opts.update(
            checkpoint=args.checkpoint, device=args.device, time_limit_s=args.mfceq_time_limit
        )
    else:
        opts["time_limit_s"] = args.time_limit
    cache = getattr(args, "row_cache", None)
    if cache is not None:
        if set_name is None:
            raise ValueError(f"evaluate {name!r}: a results cache needs set_name (got None)")
        key = cache.key(name, opts, td, set_name)
        entry = cache.load(key)
        if entry is not None:
            result, measured = entry["result"], entry["measured"]
            out = row_record(
                name,
                param,
                result["rows"],
                result["statuses"],
                result["wall_s"],
                option,
                extra,
                result.get("network_preference"),
            )
            out["cached"] = {"file": display_path(cache.path(key)), **measured}
            _log_row(out, extra, "cached: ", f" measured {measured['time']}")
            return out
    solver = make_solver(name, **opts)
    t0 = time.perf_counter()
    res = run_solver(solver, td, workers=args.workers, progress=False)
    wall_s = time.perf_counter() - t0
    pref = network_preference(solver, td) if option is not None else None
    out = row_record(name, param, res.rows, res.statuses, wall_s, option, extra, pref)
    _log_row(out, extra)
    if cache is not None:
        result = {"rows": res.rows, "statuses": dict(res.statuses), "wall_s": wall_s}
        if option is not None:
            result["network_preference"] = pref
        measured = cache.origin_now()
        path = cache.store(key, result, measured)
        out["stored"] = {"file": display_path(path), **measured}
    return out


# ------------------------------------------------------------------------------ markdown


#: Columns that get a 95 % bootstrap confidence interval beside their mean.
CI_COLUMNS = ("success_rate", "makespan", "F_avg", *(f"MIX({lam:g})" for lam in MIX_LAMBDAS))


def confidence_intervals(rows: list[dict], confidence: float = 0.95) -> dict:
    """``column -> (lo, hi)`` percentile-bootstrap intervals of a row set's reported means.

    The success rate is resampled over all instances; makespan, F_avg and MIX over the
    successful ones, as their means are (``None`` without a success).

    Example:
        >>> rows = [{"success": 1.0, "makespan": 10.0 + k, "F_avg": 1.0,
        ...          **{f"MIX({l:g})": 1.0 for l in MIX_LAMBDAS}} for k in range(4)]
        >>> ci = confidence_intervals(rows + [{"success": 0.0, "makespan": float("nan")}])
        >>> ci["success_rate"][1], ci["F_avg"], ci["makespan"][0] >= 10.0
        (1.0, (1.0, 1.0), True)
    """
    from maif.metrics import bootstrap_ci

    ok = [r for r in rows if float(r.get("success", 0.0)) > 0.5]
    out = {}
    for col in CI_COLUMNS:
        vals = (
            [float(r.get("success", 0.0)) for r in rows]
            if col == "success_rate"
            else [float(r[col]) for r in ok]
        )
        ci = bootstrap_ci(vals, confidence=confidence)
        out[col] = None if ci is None else ci[1:]
    return out


def fmt(x, nd: int = 2) -> str:
    return "-" if x is None else f"{x:.{nd}f}"


def fmt_ci(s: dict, col: str, nd: int = 2) -> str:
    """``mean [lo, hi]`` of a summary column (the mean alone when it has no interval)."""
    ci = s.get("ci", {}).get(col)
    if s[col] is None or ci is None:
        return fmt(s[col], nd)
    return f"{s[col]:.{nd}f} [{ci[0]:.{nd}f}, {ci[1]:.{nd}f}]"


def ours_cells(s: dict) -> list[str]:
    return [
        fmt_ci(s, "success_rate"),
        fmt_ci(s, "makespan"),
        fmt_ci(s, "F_avg"),
        fmt_ci(s, "MIX(0.5)"),
        fmt(s["runtime_s"], 3),
    ]


OURS_HEAD = ["success", "makespan", "F_avg", "MIX(0.5)", "runtime s"]
PAIRED_HEAD = ["MIX(0.5) - SWARM, paired (n)"]
PAPER_HEAD = ["paper success", "paper makespan", "paper F_avg", "paper MIX(0.5)"]


def paired_gap(rows: list[dict], reference: list[dict], col: str = "MIX(0.5)") -> str:
    """``mean [lo, hi] (n)``: the per-instance difference ``rows - reference`` of ``col`` over
    the ``n`` instances both solved, with its 95 % bootstrap interval (``-`` for none).

    A row's mean over its own successes compares unlike sets when the two success rates
    differ (a policy that fails the hard instances averages over easier ones); the paired
    difference does not.

    Example:
        >>> a = [{"success": 1.0, "MIX(0.5)": 30.0}, {"success": 0.0, "MIX(0.5)": float("nan")}]
        >>> b = [{"success": 1.0, "MIX(0.5)": 32.0}, {"success": 1.0, "MIX(0.5)": 40.0}]
        >>> paired_gap(a, b)
        '-2.00 [-2.00, -2.00] (1)'
        >>> paired_gap(a[1:], b[1:])
        '-'
    """
    from maif.metrics import bootstrap_ci, paired_differences

    def solved(rs: list[dict]) -> list[bool]:
        return [float(r.get("success", 0.0)) > 0.5 for r in rs]

    diffs = paired_differences(
        solved(rows), [r[col] for r in rows], solved(reference), [r[col] for r in reference]
    )
    ci = bootstrap_ci(diffs)
    return "-" if ci is None else f"{ci[0]:.2f} [{ci[1]:.2f}, {ci[2]:.2f}] ({len(diffs)})"


def md_table(head: list[str], rows: list[list[str]]) -> list[str]:
    return [
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
        *("| " + " | ".join(r) + " |" for r in rows),
    ]


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            model = next((ln.split(":", 1)[1].strip() for ln in fh if "model name" in ln), "")
    except OSError:
        model = ""
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    name = f"{model} ({cpu})" if model and model != cpu else cpu
    import torch

    return (
        f"{name}, {os.cpu_count()} CPUs ({usable} usable by this process), "
        f"Python {platform.python_version()}, torch {torch.__version__}"
    )


def git_revision(outputs: tuple[Path | None, ...] = ()) -> str:
    """The short revision of ``REPO``, with ``(uncommitted changes)`` when a tracked file differs
    from it, apart from ``outputs`` (this run's ``--out`` and ``--json``: a rerun over committed
    result files is not a change of the code that makes them)."""
    exclude = []
    for path in outputs:
        if path is None:
            continue
        try:
            rel = Path(path).resolve().relative_to(REPO.resolve())
        except ValueError:  # outside the repository
            continue
        if rel == Path("."):  # the whole tree is no output of its own
            continue
        exclude.append(f":(exclude){rel.as_posix()}")
    try:
        rev = subprocess.run(
            ["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(REPO), "status", "--porcelain", "--untracked-files=no", "--", "."]
            + exclude,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return rev + (" (uncommitted changes)" if dirty else "")


def display_path(path) -> str:
    """A path as result files name it: relative to the repository (or to the installed maif
    package, as ``<maif>/...``) when inside it, so no file carries the machine's own paths.

    Example:
        >>> display_path(REPO / "benchmarks" / "results")
        'benchmarks/results'
    """
    p = Path(path).resolve()
    import maif

    for root, label in ((REPO, None), (Path(maif.__file__).resolve().parent, "<maif>")):
        if p.is_relative_to(root):
            rel = p.relative_to(root).as_posix()
            return rel if label is None else f"{label}/{rel}"
    return str(path)


def header(title: str, args, num: int, instances: str | None = None) -> list[str]:
    """The common head of a result file; ``instances`` replaces the sentence on the sets."""
    instances = instances or (
        f"Instances: `maif generate`, seed {args.seed}, {num} per setting, cached in "
        f"`{display_path(args.cache)}`."
    )
    lines = [
        f"# {title}",
        "",
        f"Command: `{args.command}`",
        "",
        f"Machine: {args.machine}. maif revision {args.revision}.",
        "",
        f"MFC-EQ checkpoint: `{display_path(args.checkpoint)}` ({args.checkpoint_info}).",
        "",
        f"{instances} "
        f"Planners: {args.time_limit:g} s per instance, {args.workers} worker(s); "
        f"MFC-EQ: {args.mfceq_time_limit:g} s limit (the rollout stops at 256 steps), one "
        "batched rollout per set of the solver's Boltzmann policy (beta 50, greedy but for "
        "near-ties) on "
        f"{args.device} (runtime per instance = batch wall time / instances). "
        "Every plan is validated as in `maif evaluate`.",
        "",
        "**Means over the successful instances** of each row (makespan, F_avg, MIX, runtime); "
        "success rate over all instances; `-`: no successful instance. `m [lo, hi]`: the mean "
        "and its 95 % percentile-bootstrap confidence interval (10,000 resamples, seeded; "
        "`maif.metrics.bootstrap_ci`), over the same instances as the mean.",
        "",
    ]
    return lines


def row_label(record: dict) -> str:
    """A row of a result file in words: its setting key (if any), solver and parameter.

    Example:
        >>> row_label({"key": "(32, 10)", "row": "mfceq_shield", "solver": "mfceq", "param": 0.5})
        '(32, 10) MFC-EQ + CS-PIBT shield (lam 0.5)'
        >>> row_label({"solver": "swarm", "param": 1.1})
        'SWARM (w 1.1)'
    """
    row = record.get("row", record["solver"])
    label = f"{LABEL[row]} ({row_param(record, PARAM_LABEL[row])})"
    return f"{record['key']} {label}" if "key" in record else label


def cache_note(records: list[dict]) -> list[str]:
    """The paragraph of a result file that names its rows loaded from the results cache, and
    where and when each was measured (nothing when no row was).

    Example:
        >>> measured = {"file": "f.json", "time": "2025-01-02T03:04Z", "machine": "box",
        ...             "revision": "abc", "workers": 2, "command": "cmd"}
        >>> note = cache_note([{"solver": "swarm", "param": 1.0, "cached": measured},
        ...                    {"solver": "spp", "param": 0.5}])
        >>> note[1][:47]
        '**1 of the 2 rows came from the results cache**'
        >>> note[3]
        '- measured on box, maif revision abc, 2 worker(s): SWARM (w 1) at 2025-01-02T03:04Z.'
        >>> cache_note([{"solver": "spp", "param": 0.5}])
        []
    """
    hits = [r for r in records if "cached" in r]
    if not hits:
        return []
    origins: dict[tuple, list[str]] = {}
    for r in hits:
        m = r["cached"]
        where = (m["machine"], m["revision"], m.get("workers", "?"))
        origins.setdefault(where, []).append(f"{row_label(r)} at {m['time']}")
    lines = [
        "",
        f"**{len(hits)} of the {len(records)} rows came from the results cache** "
        "(`--results-cache`, one file per row; `--no-results-cache` recomputes every row): this "
        "run loaded them instead of computing them, so their numbers, and their runtime "
        "column, are those of the run that measured them:",
        "",
    ]
    lines += [
        f"- measured on {machine}, maif revision {rev}, {workers} worker(s): "
        + "; ".join(rows)
        + "."
        for (machine, rev, workers), rows in origins.items()
    ]
    return lines


# ------------------------------------------------------------------------------ groups


def _argmin(values: list[float | None]) -> int | None:
    ok = [(v, k) for k, v in enumerate(values) if v is not None]
    return min(ok)[1] if ok else None


def table1_body(
    summaries: list[dict], label: str = "omega(lam)", notes: list[str] | None = None
) -> tuple[list[str], list[bool | None]]:
    """Table I's markdown rows (one summary per preference of :data:`MIX_LAMBDAS`) and, per
    MIX(lam) column, whether omega(lam) minimises it (``None``: no row with a success).

    Example:
        >>> rows = [{"success_rate": 1.0, "makespan": 10.0 - k, "F_avg": 1.0 + k,
        ...          "runtime_s": 0.1, **{f"MIX({l:g})": l * (10 - k) + (1 - l) * (1 + k)
        ...                               for l in MIX_LAMBDAS}} for k in range(5)]
        >>> lines, minimised = table1_body(rows)
        >>> minimised
        [True, False, False, False, True]
        >>> lines[-1].split('? ')[1][:20]
        '2 of 5: MIX(0.1): ye'
    """
    mix_cols = [f"MIX({lam:g})" for lam in MIX_LAMBDAS]
    ours_min = [_argmin([s[c] for s in summaries]) for c in mix_cols]
    paper_min = [_argmin([PAPER_T1[lam][2 + j] for lam in MIX_LAMBDAS]) for j in range(5)]
    head = [label, "success", "makespan", "F_avg", *mix_cols, "runtime s"]
    head += ["paper makespan", "paper F_avg", *(f"paper {c}" for c in mix_cols)]
    rows = []
    for k, (lam, s) in enumerate(zip(MIX_LAMBDAS, summaries, strict=True)):
        mix = [fmt_ci(s, c) for c in mix_cols]
        mix = [f"**{v}**" if ours_min[j] == k else v for j, v in enumerate(mix)]
        p = PAPER_T1[lam]
        pmix = [f"**{p[2 + j]:.2f}**" if paper_min[j] == k else f"{p[2 + j]:.2f}" for j in range(5)]
        rows.append(
            [
                f"{lam:g}" + (f" ({notes[k]})" if notes else ""),
                fmt_ci(s, "success_rate"),
                fmt_ci(s, "makespan"),
                fmt_ci(s, "F_avg"),
                *mix,
                fmt(s["runtime_s"], 3),
                fmt(p[0]),
                fmt(p[1]),
                *pmix,
            ]
        )
    minimised: list[bool | None] = []
    verdict = []
    for j, lam in enumerate(MIX_LAMBDAS):
        k = ours_min[j]
        minimised.append(None if k is None else MIX_LAMBDAS[k] == lam)
        if k is None:
            verdict.append(f"MIX({lam:g}): no successful row")
        elif minimised[-1]:
            verdict.append(f"MIX({lam:g}): yes")
        else:
            other = MIX_LAMBDAS[k]
            row = f"omega({other:g})" if label == "omega(lam)" else f"{label} = {other:g}"
            verdict.append(f"MIX({lam:g}): no, {row}")
    lines = [
        *md_table(head, rows),
        "",
        f"Is MIX(lam) minimised by the matching row {label}? "
        f"{sum(m is True for m in minimised)} of {len(MIX_LAMBDAS)}: "
        + "; ".join(verdict)
        + ". (Paper: 5 of 5.)",
    ]
    return lines, minimised


def run_table1(args, records: list[dict]) -> tuple[list[str], dict]:
    setting = Setting(48, 9, 16)
    td = instance_set(setting, args.num, args.seed, args.cache)
    set_name = setting.cache_name(args.num, args.seed)
    res, mixed = [], []
    for lam in MIX_LAMBDAS:
        r = evaluate("mfceq", lam, td, args, set_name=set_name)
        records.append({"group": "table1", "setting": asdict(setting), **r})
        res.append(r)
    for lam in MIX_LAMBDAS:
        r = evaluate("mfceq", lam, td, args, option="mix_lambda", set_name=set_name)
        records.append({"group": "table1", "setting": asdict(setting), **r})
        mixed.append(r)
    body, _ = table1_body([r["summary"] for r in res])
    notes = [f"net lam {r['network_preference']:g}" for r in mixed]
    body_mix, _ = table1_body([r["summary"] for r in mixed], "solver.mix_lambda", notes)
    lines = header(
        "Paper Table I: MFC-EQ with different preferences, scored by MIX(lam)", args, args.num
    )
    lines += [
        f"### {setting.describe()}",
        "",
        "Bold: the minimum of each MIX column (ours: among the rows with a success; the "
        "paper's bold entries are its diagonal). The paper reports no success rate for Table I.",
        "",
        "**The raw network preference** (`solver.preference = lam`, the paper's omega(lam)):",
        "",
        *body,
        "",
        "**The preference chosen for the trade-off** (`solver.mix_lambda = lam`: the checkpoint's "
        "calibration table, or the analytic map `mu / (mu + 0.075 (1 - mu))` without one; the "
        "network preference it picked is in brackets). The paper numbers repeat for reference.",
        "",
        *body_mix,
    ]
    return lines, {"kind": "table1", "res": res, "title": f"Table I, {setting.describe()}"}


def table_settings(group: str) -> tuple[str, str, list[tuple[tuple, Setting]], dict]:
    if group == "table2":
        items = [((L, M), Setting(L, 9, M)) for L in (32, 48, 64) for M in (10, 20, 30)]
        return "Paper Table II: numbers of agents (f = 9)", "(L, M)", items, PAPER_T2
    if group == "table3":
        items = [((L, f), Setting(L, f, 16)) for L in (32, 48, 64) for f in (7, 9, 11)]
        return "Paper Table III: formation sizes (M = 16)", "(L, f)", items, PAPER_T3
    if group == "table4":
        items = [
            (M, Setting(32, 9, M, dynamic=True, switch_step=30))
            for M in (10, 15, 20, 25, 30, 35, 40)
        ]
        title = "Paper Table IV: dynamic formation (32 x 32, f = 9, switch at t = 30)"
        return title, "M", items, PAPER_T4
    raise ValueError(group)


MFCEQ_OPTION_TEXT = {
    "preference": "lam = 0.5 (the raw network preference, the paper's omega(0.5))",
    "mix_lambda": "mix_lambda = 0.5 (the network preference the checkpoint's calibration table "
    "picks for MIX(0.5), in brackets; `--mfceq-option preference` gives the raw omega(0.5))",
}


def row_param(record: dict, label: str) -> str:
    """``lam 0.5``, or ``mix_lambda 0.5 -> net lam 0.8`` for a row run with ``mix_lambda``.

    Example:
        >>> row_param({"param": 0.5}, "lam")
        'lam 0.5'
        >>> row_param({"param": 0.5, "option": "mix_lambda", "network_preference": 0.8}, "lam")
        'mix_lambda 0.5 -> net lam 0.8'
    """
    if record.get("option") == "mix_lambda":
        pref = record.get("network_preference")
        net = "net lam per start layout" if pref is None else f"net lam {pref:g}"
        return f"mix_lambda {record['param']:g} -> {net}"
    return f"{label} {record['param']:g}"


def table_rows(group: str, setting: Setting) -> list[tuple[str, str, float, dict]]:
    """The rows of one setting of Tables II-IV and the ``movingai`` group: ``(row, solver,
    param, extra options)``.

    :data:`TABLE_SOLVERS`, plus in :data:`EXTRA_GROUPS`, right after the pure policy's row,
    the :data:`EXTRA_ROWS`: the MFC-EQ policy with the shield (:data:`SHIELD_ROW`), with the
    stall escape (:data:`ESCAPE_ROW`) and with both (:data:`ESCAPE_SHIELD_ROW`).

    Example:
        >>> [r[0] for r in table_rows("table3", Setting(48, 9, 16))]
        ['mfceq', 'mfceq_shield', 'mfceq_escape', 'mfceq_escape_shield', 'spp', 'swarm']
        >>> table_rows("table2", Setting(48, 9, 20))[2]
        ('mfceq_escape', 'mfceq', 0.5, {'escape': 3})
    """
    rows = [(name, name, param, {}) for name, param in TABLE_SOLVERS]
    if group not in EXTRA_GROUPS:
        return rows
    k = next(i for i, r in enumerate(rows) if r[0] == "mfceq")
    extra = [(row, "mfceq", rows[k][2], dict(options)) for row, options in EXTRA_ROWS]
    return rows[: k + 1] + extra + rows[k + 1 :]


def extra_row_notes(rows: set[str]) -> list[str]:
    """The paragraphs that explain the extra MFC-EQ rows among ``rows`` (row keys).

    Example:
        >>> extra_row_notes({"mfceq", "spp"})
        []
        >>> extra_row_notes({"mfceq_escape"})[0][:25]
        '**MFC-EQ + stall escape**'
    """
    lines = []
    if SHIELD_ROW in rows:
        lines += [
            f"**{LABEL[SHIELD_ROW]}** (beyond the paper; issue 15): the same MFC-EQ policy "
            "(the same preference, checkpoint and sampling) executed through the CS-PIBT "
            "execution-time collision shield (`solver.shield=pibt`, `maif.solvers.shield`, "
            "after Veerapaneni et al. 2024): each step PIBT turns the agents' ranked actions "
            "(the policy's own action first) into a joint action without collisions. No "
            "training is involved. Its own row beside the pure policy's row (which it never "
            "replaces); the paper has no numbers for it (`-`).",
            "",
        ]
    if ESCAPE_ROW in rows:
        patience = ESCAPE_OPTIONS["escape"]
        lines += [
            f"**{LABEL[ESCAPE_ROW]}** (beyond the paper; issue 15): the same MFC-EQ policy "
            f"with the execution-time stall escape (`solver.escape={patience}`, "
            "`maif.solvers.escape`): each step, every agent off its goal that has not moved "
            f"for {patience} steps, and every agent on its goal 4-adjacent to one, draws its "
            "action from the same network's `softmax(2 omega^T Q)` instead of the policy's "
            "beta-50 action, so a seated agent can make way. No training is involved. Its "
            "own row beside the pure policy's (which it never replaces); the paper has no "
            "numbers for it (`-`).",
            "",
        ]
    if ESCAPE_SHIELD_ROW in rows:
        lines += [
            f"**{LABEL[ESCAPE_SHIELD_ROW]}** (beyond the paper; issue 15): both execution "
            "rules on the same policy: the stall escape's draws (and every other agent's "
            "policy action) are the agents' first choices, which the CS-PIBT shield turns into "
            "a joint action without collisions. Its own row too, no paper numbers (`-`).",
            "",
        ]
    return lines


def run_rows(
    group: str, setting: Setting, td, set_name: str, args, records: list[dict], fields: dict
) -> list[tuple[str, dict, str]]:
    """Evaluate every row of :func:`table_rows` on one set: ``(row, result, label)`` each, and
    each result appended to ``records`` with the group, ``fields`` (the record's setting and
    key) and the row key."""
    out = []
    for row, name, param, extra in table_rows(group, setting):
        option = args.mfceq_option if name == "mfceq" else None
        r = evaluate(name, param, td, args, option=option, extra=extra or None, set_name=set_name)
        records.append({"group": group, **fields, "row": row, **r})
        out.append((row, r, f"{LABEL[row]} ({row_param(r, PARAM_LABEL[row])})"))
    return out


def run_table(group: str, args, records: list[dict]) -> tuple[list[str], dict]:
    title, key_name, items, paper = table_settings(group)
    rows, points, setting_rows = [], [], []
    seen: set[str] = set()
    for key, setting in items:
        td = instance_set(setting, args.num, args.seed, args.cache)
        set_name = setting.cache_name(args.num, args.seed)
        fields = {"setting": asdict(setting), "key": str(key)}
        done = run_rows(group, setting, td, set_name, args, records, fields)
        for row, r, label in done:
            p = paper[key].get(row)  # the extra rows have no paper numbers
            seen.add(row)
            rows.append(
                [
                    str(key),
                    label,
                    *ours_cells(r["summary"]),
                    "-",  # the paired gap to SWARM, once the setting's SWARM row is known
                    *(fmt(v) for v in (p or (None,) * len(PAPER_HEAD))),
                ]
            )
            points.append((str(key), row, r["summary"], p))
            setting_rows.append((len(rows) - 1, row, r.get("rows") or []))
        swarm = [inst for _, row, inst in setting_rows if row == "swarm"]
        for k, row, inst in setting_rows:
            if swarm and row != "swarm" and inst:
                rows[k][2 + len(OURS_HEAD)] = paired_gap(inst, swarm[0])
        setting_rows.clear()
    lines = header(title, args, args.num)
    lines += [
        f"Settings: {items[0][1].describe()} ... {items[-1][1].describe()}; "
        f"MFC-EQ {MFCEQ_OPTION_TEXT[args.mfceq_option]}, SPP lam = 0.5, SWARM w = 1.0 (the "
        "paper's parameters).",
        "",
    ]
    lines += extra_row_notes(seen)
    lines += [
        f"`{PAIRED_HEAD[0]}`: the per-instance MIX(0.5) of the row minus our SWARM's on the "
        "same instance, over the n instances both solved, with its 95 % bootstrap interval "
        "(`maif.metrics.bootstrap_ci`): a row's own mean averages over its own successes, "
        "so when the success rates differ only the paired difference compares like with like.",
        "",
    ]
    lines += md_table([key_name, "solver", *OURS_HEAD, *PAIRED_HEAD, *PAPER_HEAD], rows)
    return lines, {"kind": "table", "points": points, "title": title, "key_name": key_name}


def run_fig4(group: str, args, records: list[dict]) -> tuple[list[str], dict]:
    small = group == "fig4_small"
    setting = Setting(20, 3, 3, density=0.15) if small else Setting(32, 9, 20)
    num = min(args.num, args.jsa_num) if small else args.num
    td = instance_set(setting, num, args.seed, args.cache)
    set_name = setting.cache_name(num, args.seed)
    sweeps = {k: args.sweep.get(k, v) for k, v in SWEEPS[group].items()}
    sweeps = {k: v for k, v in sweeps.items() if v}  # `--sweep NAME=` drops a solver
    series: dict[str, list[tuple[float, dict]]] = {}
    rows = []
    for name, values in sweeps.items():
        for param in values:
            r = evaluate(name, param, td, args, set_name=set_name)
            records.append({"group": group, "setting": asdict(setting), **r})
            series.setdefault(name, []).append((param, r["summary"]))
            rows.append(
                [LABEL[name], f"{PARAM_LABEL[name]} = {param:g}", *ours_cells(r["summary"])]
            )
    which = "small" if small else "large"
    lines = header(f"Paper Fig. 4 ({which}): makespan / formation trade-off", args, num)
    lines += [
        f"### {setting.describe()}",
        "",
        "One row per parameter value: the mean point over the successful instances (plotted in "
        f"`paper_{group}.png`, makespan on x, F_avg on y). The paper gives Fig. 4 only as a "
        "plot, so there are no paper numbers here."
        + (
            f" All solvers of this setting run on the same {num} instances (`--jsa-num` caps "
            "them: JSA* is slow)."
            if small
            else ""
        ),
        "",
        *md_table(["solver", "param", *OURS_HEAD], rows),
    ]
    title = f"Fig. 4 ({which}): {setting.describe()}, {num} instances"
    return lines, {"kind": "fig4", "series": series, "title": title}


#: The ``movingai`` group: MovingAI's ``random-32-32-10`` with 10 agents per instance, or its
#: stand-in from the generator's scattered layout.
MOVINGAI_SETTING = Setting(32, None, 10, layout="scattered")
#: Issue 15's target for MFC-EQ on these instances.
MOVINGAI_TARGET = 0.75


def movingai_instances(args) -> tuple[object, str]:
    """The ``movingai`` group's instance set and the sentence that describes it.

    With ``--movingai-map`` and ``--movingai-scen``: one instance per scenario file (its first
    10 agents, their goals the desired formation), at most ``--num`` of them; else the
    generator's scattered layout through the cache (:func:`instance_set`).
    """
    from maif.data import load_movingai

    M = MOVINGAI_SETTING.num_agents
    if args.movingai_map is None:
        td = instance_set(MOVINGAI_SETTING, args.num, args.seed, args.cache)
        text = (
            f"Instances: `maif generate layout=scattered map_size=32 agents={M} density=0.1`, "
            f"seed {args.seed}, {args.num} instances, cached in `{display_path(args.cache)}` "
            "(the stand-in for MovingAI's random-32-32-10 scenarios: obstacles anywhere, starts "
            "and goals uniform over the free cells, each goal reachable from its start)."
        )
        return td, text
    scens = list(args.movingai_scen)[: args.num]
    td = load_movingai(args.movingai_map, scens, num_agents=M)
    names = ", ".join(f"`{Path(p).name}`" for p in scens)
    text = (
        f"Instances: MovingAI `{Path(args.movingai_map).name}` with the first {M} agents of "
        f"each of {len(scens)} scenario files ({names}; `maif.data.load_movingai`)."
    )
    return td, text


def movingai_set_name(args) -> str:
    """The name of the ``movingai`` group's instance set in the results cache key: the cache
    name of the generated set, or ``movingai_<map>_n<files>_M10`` for MovingAI files.

    Example:
        >>> args = argparse.Namespace(movingai_map=None, num=5, seed=1)
        >>> movingai_set_name(args)
        'L32_scattered_M10_d0.1_n5_s1'
        >>> args.movingai_map, args.movingai_scen = Path("random-32-32-10.map"), ["a", "b"]
        >>> movingai_set_name(args)
        'movingai_random-32-32-10_n2_M10'
    """
    M = MOVINGAI_SETTING.num_agents
    if args.movingai_map is None:
        return MOVINGAI_SETTING.cache_name(args.num, args.seed)
    n = len(list(args.movingai_scen)[: args.num])
    return f"movingai_{Path(args.movingai_map).stem}_n{n}_M{M}"


def run_movingai(args, records: list[dict]) -> tuple[list[str], dict]:
    from maif.metrics import formation_deviation

    td, source = movingai_instances(args)
    set_name = movingai_set_name(args)
    n, M = td["starts"].shape[:2]
    H, W = td["grid"].shape[-2:]
    F0 = sum(float(formation_deviation(td["starts"][i], td["goals"][i])) for i in range(n)) / n
    key = f"{H}x{W}, M={M}"
    rows, points, summaries = [], [], {}
    done = run_rows("movingai", MOVINGAI_SETTING, td, set_name, args, records, {"key": key})
    for row, r, label in done:  # as in Tables II-IV
        rows.append([key, label, *ours_cells(r["summary"])])
        points.append((key, row, r["summary"], None))
        summaries[row] = r["summary"]
    mfceq = summaries["mfceq"]
    met = mfceq["success_rate"] >= MOVINGAI_TARGET
    title = "Beyond the paper: scattered starts and goal formations (MovingAI-style)"
    lines = header(title, args, n, instances=source)
    lines += [
        f"Settings: {H} x {W}, density 0.1, M = {M}; the desired formation is the goal shape, so "
        f"agents start out of formation (mean F(0) = {F0:.2f} over the {n} instances; F_avg "
        f"counts it). MFC-EQ {MFCEQ_OPTION_TEXT[args.mfceq_option]}, SPP lam = 0.5, SWARM "
        "w = 1.0. The paper has no such table.",
        "",
        *md_table(["instances", "solver", *OURS_HEAD], rows),
        "",
        f"Target (issue 15): MFC-EQ success >= {MOVINGAI_TARGET:g}: "
        f"{'met' if met else 'not met'} ({mfceq['success_rate']:.2f}; the pure policy's row).",
        "",
        *extra_row_notes(set(summaries)),
    ]
    spec = {
        "kind": "table",
        "points": points,
        "title": f"{title.split(': ')[1]}, {key}, {n} instances",
        "key_name": "instances",
        "paper": False,
    }
    return lines, spec


# ------------------------------------------------------------------------------ plots


def plot(spec: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if spec["kind"] == "fig4":
        fig, ax = plt.subplots(figsize=(6.4, 4.8))
        for name, pts in spec["series"].items():
            xy = [(p, s["makespan"], s["F_avg"]) for p, s in pts if s["makespan"] is not None]
            label = f"{LABEL[name]} ({PARAM_LABEL[name]})"
            if not xy:
                ax.plot([], [], "o-", color=COLORS[name], label=f"{label}: no success")
                continue
            ax.plot(
                [x for _, x, _ in xy],
                [y for *_, y in xy],
                "o-",
                color=COLORS[name],
                label=label,
                markersize=4,
            )
            for p, x, y in xy:
                ax.annotate(
                    f"{p:g}",
                    (x, y),
                    fontsize=6,
                    xytext=(2, 2),
                    textcoords="offset points",
                    color=COLORS[name],
                )
        ax.set_xlabel("makespan (mean over successes)")
        ax.set_ylabel("F_avg (mean over successes)")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    elif spec["kind"] == "table1":
        fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.5))
        ours = [(r["param"], r["summary"]) for r in spec["res"]]
        xy = [(p, s["makespan"], s["F_avg"]) for p, s in ours if s["makespan"] is not None]
        if xy:
            a1.plot(
                [x for _, x, _ in xy],
                [y for *_, y in xy],
                "o-",
                color=COLORS["mfceq"],
                label="MFC-EQ (ours)",
            )
            for p, x, y in xy:
                a1.annotate(f"{p:g}", (x, y), fontsize=7, xytext=(2, 2), textcoords="offset points")
        else:
            a1.plot([], [], "o-", color=COLORS["mfceq"], label="MFC-EQ (ours): no success")
        px = [PAPER_T1[lam][0] for lam in MIX_LAMBDAS]
        py = [PAPER_T1[lam][1] for lam in MIX_LAMBDAS]
        a1.plot(px, py, "s--", color="gray", mfc="none", label="MFC-EQ (paper)")
        for lam, x, y in zip(MIX_LAMBDAS, px, py, strict=True):
            a1.annotate(
                f"{lam:g}",
                (x, y),
                fontsize=7,
                xytext=(2, 2),
                textcoords="offset points",
                color="gray",
            )
        a1.set_xlabel("makespan")
        a1.set_ylabel("F_avg")
        a1.set_title("omega(lam): mean points", fontsize=9)
        a1.legend(fontsize=8)
        a1.grid(alpha=0.3)
        # right: each MIX(lam') column minus its minimum over the preferences; a row at 0 is
        # the column's minimiser (Table I's claim: omega(lam) is at 0 in the MIX(lam) column)
        cmap = plt.get_cmap("viridis")
        cols = [f"MIX({lam:g})" for lam in MIX_LAMBDAS]
        ours_best = [min((s[c] for _, s in ours if s[c] is not None), default=None) for c in cols]
        paper_best = [min(PAPER_T1[lam][2 + j] for lam in MIX_LAMBDAS) for j in range(5)]
        for k, (p, s) in enumerate(ours):
            color = cmap(k / max(len(ours) - 1, 1))
            gaps = [
                (lam, s[c] - b)
                for lam, c, b in zip(MIX_LAMBDAS, cols, ours_best, strict=True)
                if s[c] is not None
            ]
            if gaps:
                a2.plot(*zip(*gaps, strict=True), "o-", color=color, label=f"omega({p:g}) ours")
            a2.plot(
                MIX_LAMBDAS,
                [PAPER_T1[p][2 + j] - paper_best[j] for j in range(5)],
                "s:",
                color=color,
                mfc="none",
                label=f"omega({p:g}) paper",
            )
        a2.set_xlabel("lam of the MIX(lam) column")
        a2.set_ylabel("MIX(lam) - column minimum")
        a2.set_title("gap to the best preference per MIX column (0: minimiser)", fontsize=9)
        a2.legend(fontsize=6, ncol=2)
        a2.grid(alpha=0.3)
    else:
        metrics = [
            ("success rate", "success_rate", 0),
            ("makespan", "makespan", 1),
            ("F_avg", "F_avg", 2),
            ("MIX(0.5)", "MIX(0.5)", 3),
        ]
        keys = list(dict.fromkeys(k for k, *_ in spec["points"]))
        series = list(dict.fromkeys(n for _, n, *_ in spec["points"]))
        fig, axes = plt.subplots(2, 2, figsize=(11, 8))
        for ax, (title, col, j) in zip(axes.flat, metrics, strict=True):
            for name in series:
                pts = [
                    (keys.index(k), s[col], None if p is None else p[j])
                    for k, n, s, p in spec["points"]
                    if n == name
                ]
                xs = [x for x, y, _ in pts if y is not None]
                ax.plot(
                    xs,
                    [y for _, y, _ in pts if y is not None],
                    "o-",
                    color=COLORS[name],
                    label=f"{LABEL[name]} ours",
                )
                if spec.get("paper", True) and any(q is not None for *_, q in pts):
                    ax.plot(
                        [x for x, *_ in pts],
                        [q for *_, q in pts],
                        "s--",
                        color=COLORS[name],
                        mfc="none",
                        alpha=0.6,
                        label=f"{LABEL[name]} paper",
                    )
            ax.set_xticks(range(len(keys)), keys, rotation=60, fontsize=7)
            ax.set_xlabel(spec["key_name"], fontsize=8)
            ax.set_title(title, fontsize=9)
            ax.grid(alpha=0.3)
        axes[0, 0].legend(fontsize=7)
    paper = spec["kind"] != "fig4" and spec.get("paper", True)
    fig.suptitle(spec["title"] + " (solid: ours, dashed: paper)" * paper, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ------------------------------------------------------------------------------ main


def parse_sweep(items: list[str]) -> dict[str, tuple[float, ...]]:
    out: dict[str, tuple[float, ...]] = {}
    for item in items:
        name, sep, values = item.partition("=")
        if not sep or name not in PARAM:
            raise ValueError(f"--sweep wants SOLVER=V1,V2,... with SOLVER in {list(PARAM)}")
        out[name] = tuple(float(v) for v in values.split(",") if v.strip())
    return out


def parse_groups(text: str) -> list[str]:
    out: list[str] = []
    for g in (g.strip() for g in text.split(",")):
        if not g:
            continue
        if g not in GROUPS and g not in ALIASES:
            raise ValueError(f"unknown group {g!r}; groups: {', '.join(GROUPS)}, fig4, all")
        out += [x for x in ALIASES.get(g, (g,)) if x not in out]
    return out


def checkpoint_info(path: Path) -> str:
    from maif.trainers.checkpoint import read_checkpoint

    c = read_checkpoint(path).get("counters", {})
    return f"{c.get('frames', '?')} frames, {c.get('updates', '?')} updates"


def main(argv: list[str] | None = None) -> int:
    """Run the groups and write ``paper_<group>.md`` / ``.png``; returns the exit code."""
    from maif.solvers.learned import PACKAGED_CHECKPOINT
    from maif.trainers.checkpoint import resolve_checkpoint

    p = argparse.ArgumentParser(
        prog="benchmarks/paper_tables.py",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--groups", default="all", help="comma-separated: " + ", ".join(GROUPS) + ", fig4, all"
    )
    p.add_argument("--checkpoint", default=None, help="MFC-EQ checkpoint (packaged model)")
    p.add_argument("--quick", action="store_true", help="10 instances (5 small trade-off), 60 s")
    p.add_argument("--num", type=int, default=None, help="instances per setting (100)")
    p.add_argument("--jsa-num", type=int, default=None, help="cap on the small setting (100)")
    p.add_argument("--seed", type=int, default=0, help="maif generate --seed (0)")
    default_workers = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1
    p.add_argument(
        "--workers",
        type=int,
        default=default_workers,
        help=f"planner processes ({default_workers}: the usable CPUs)",
    )
    p.add_argument(
        "--time-limit",
        type=float,
        default=None,
        help="planner seconds per instance (300; --quick: 60)",
    )
    p.add_argument("--mfceq-time-limit", type=float, default=30.0, help="MFC-EQ seconds (30)")
    p.add_argument(
        "--mfceq-option",
        choices=("mix_lambda", "preference"),
        default="mix_lambda",
        help="Tables II-IV: MFC-EQ's 0.5 is solver.mix_lambda (default: the calibrated network "
        "preference for MIX(0.5)) or solver.preference (the raw omega(0.5) of the paper)",
    )
    p.add_argument("--device", default="cpu", help="MFC-EQ device (cpu)")
    p.add_argument(
        "--sweep",
        action="append",
        default=[],
        metavar="SOLVER=V1,V2",
        help="replace a fig4 sweep's values (repeatable; empty drops the solver)",
    )
    p.add_argument(
        "--movingai-map",
        type=Path,
        default=None,
        help="movingai group: a MovingAI .map (default: the generator's scattered layout)",
    )
    p.add_argument(
        "--movingai-scen",
        type=Path,
        nargs="+",
        default=[],
        help="movingai group: its .scen files (one instance each, the first 10 agents)",
    )
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output directory")
    p.add_argument("--cache", type=Path, default=DEFAULT_CACHE, help="instance-set cache")
    p.add_argument(
        "--results-cache",
        type=Path,
        default=DEFAULT_RESULTS_CACHE,
        help="per-row results cache (benchmarks/.cache/results)",
    )
    p.add_argument(
        "--no-results-cache",
        action="store_true",
        help="compute every row; read and write no results cache",
    )
    p.add_argument("--json", type=Path, default=None, help="also dump every raw result here")
    p.add_argument(
        "--import-results",
        type=Path,
        nargs="+",
        default=[],
        metavar="JSON",
        help="earlier --json dumps whose rows serve this run where their results cache key "
        "matches (e.g. the committed planner rows of benchmarks/results/full/raw_*.json)",
    )
    args = p.parse_args(argv)
    try:
        groups = parse_groups(args.groups)
        args.sweep = parse_sweep(args.sweep)
    except ValueError as err:
        p.error(str(err))
    args.num = args.num or (10 if args.quick else 100)
    args.jsa_num = args.jsa_num or (5 if args.quick else 100)
    if args.time_limit is None:
        args.time_limit = 60.0 if args.quick else 300.0
    if min(args.num, args.jsa_num, args.workers) < 1:
        p.error("--num, --jsa-num and --workers must be >= 1")
    if args.results_cache.exists() and not args.results_cache.is_dir():
        p.error(f"--results-cache {args.results_cache} is not a directory")
    if (args.movingai_map is None) != (not args.movingai_scen):
        p.error("--movingai-map and --movingai-scen go together")
    ckpt = args.checkpoint or PACKAGED_CHECKPOINT
    try:
        args.checkpoint = str(resolve_checkpoint(ckpt))
        args.checkpoint_info = checkpoint_info(Path(args.checkpoint))
    except ValueError as err:
        hint = (
            f"no --checkpoint given and the packaged model {PACKAGED_CHECKPOINT} is missing; "
            "train one (maif train experiment=paper out_dir=DIR) and pass --checkpoint DIR"
            if args.checkpoint is None
            else str(err)
        )
        p.error(f"MFC-EQ checkpoint: {hint}")
    given = sys.argv[1:] if argv is None else argv
    args.command = shlex.join(
        [
            "python",
            "benchmarks/paper_tables.py",
            *(display_path(a) if os.path.isabs(a) else a for a in given),
        ]
    )
    args.machine = machine()
    args.revision = git_revision((args.out, args.json))
    args.row_cache = (
        None
        if args.no_results_cache
        else ResultsCache(
            args.results_cache,
            origin={
                "machine": args.machine,
                "revision": args.revision,
                "workers": args.workers,
                "command": args.command,
            },
        )
    )
    if args.import_results and args.row_cache is None:
        p.error("--import-results needs the results cache (drop --no-results-cache)")
    for path in args.import_results:
        try:
            args.row_cache.import_records(json.loads(path.read_text()), display_path(path))
        except (OSError, ValueError) as err:
            p.error(f"--import-results {path}: {err}")
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", stream=sys.stderr)
    args.out.mkdir(parents=True, exist_ok=True)
    records: list[dict] = []
    t_all = time.perf_counter()
    for group in groups:
        t0 = time.perf_counter()
        first = len(records)
        log.info("group %s", group)
        if group == "table1":
            lines, spec = run_table1(args, records)
        elif group.startswith("table"):
            lines, spec = run_table(group, args, records)
        elif group == "movingai":
            lines, spec = run_movingai(args, records)
        else:
            lines, spec = run_fig4(group, args, records)
        lines += cache_note(records[first:])
        lines += ["", f"Wall time of this group: {time.perf_counter() - t0:.0f} s.", ""]
        md = args.out / f"paper_{group}.md"
        md.write_text("\n".join(lines))
        plot(spec, args.out / f"paper_{group}.png")
        log.info("wrote %s and %s\n%s", md, md.with_suffix(".png").name, "\n".join(lines))
        if args.json:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(records, indent=1, default=str))
    log.info("all groups: %.0f s", time.perf_counter() - t_all)
    return 0


if __name__ == "__main__":
    sys.exit(main())
