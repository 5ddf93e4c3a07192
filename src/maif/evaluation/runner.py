"""Run any solver on an instance set, validate every answer, score and save it.

:func:`run_solver` plans every instance (in ``workers`` forked processes for per-instance
solvers, or through the solver's own ``solve_set`` for batched ones), passes each plan through
:func:`maif.planners.validate.validate_solution` and returns the solution set of DESIGN §2 with
one metrics row per instance. A failed, timed-out, crashed or invalid plan is recorded as a
failure (``success = False``, ``makespan = -1``, ``nan`` metrics), never dropped; the reason is
counted in ``statuses`` and logged.

Time limits: planners check their own ``time_limit_s`` cooperatively; in addition every
per-instance call runs under a hard ``SIGALRM`` guard of ``1.2 * limit + HARD_LIMIT_SLACK_S``
seconds (POSIX,
in worker processes and in the main thread), so a stuck solver cannot stall the run.

Example:
    >>> from maif.envs.grid import parse_map
    >>> from maif.data import make_instance_set
    >>> from maif.evaluation.runner import run_solver
    >>> from maif.planners.spp import SPP
    >>> td = make_instance_set(**parse_map("a.A"))
    >>> res = run_solver(SPP(lam=1.0), td, progress=False)
    >>> res.solutions["makespan"].tolist(), res.rows[0]["F_avg"]
    ([2], 0.0)
"""

from __future__ import annotations

import json
import logging
import multiprocessing as mp
import signal
import sys
import threading
import time
import traceback
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from tensordict import TensorDict

from maif.data.solutions import METRIC_COLUMNS, make_solution_set, save_solutions, summarize
from maif.planners.common import Instance, Plan
from maif.planners.validate import InvalidSolutionError, validate_solution

__all__ = ["EvaluationResult", "run_solver", "evaluate_to_dir"]

log = logging.getLogger(__name__)


class _HardTimeoutError(Exception):
    pass


def _alarm(signum, frame):  # pragma: no cover - only fires on stuck solvers
    raise _HardTimeoutError()


#: Seconds added to ``1.2 * time_limit_s`` for the hard per-instance guard.
HARD_LIMIT_SLACK_S = 5.0


def _hard_limit(solver) -> float | None:
    lim = getattr(solver, "time_limit_s", None)
    return None if lim is None else 1.2 * float(lim) + HARD_LIMIT_SLACK_S


def _solve_guarded(solver, inst: Instance) -> Plan:
    """``solver.solve(inst)`` with a hard alarm and every exception turned into a failure."""
    limit = _hard_limit(solver)
    use_alarm = (
        limit is not None
        and hasattr(signal, "SIGALRM")
        and threading.current_thread() is threading.main_thread()
    )
    t0 = time.perf_counter()
    old = None
    try:
        if use_alarm:
            old = signal.signal(signal.SIGALRM, _alarm)
            signal.setitimer(signal.ITIMER_REAL, limit)
        plan = solver.solve(inst)
    except _HardTimeoutError:
        plan = Plan(None, "timeout", time.perf_counter() - t0, {}, "hard time limit")
    except Exception as err:  # noqa: BLE001 - a crash is a failure, recorded and logged
        plan = Plan(
            None,
            "error",
            time.perf_counter() - t0,
            {},
            f"{type(err).__name__}: {err}\n{traceback.format_exc()}",
        )
    finally:
        if use_alarm:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, old)
    return plan


_WORKER_SOLVER = None


def _worker_init(solver) -> None:
    global _WORKER_SOLVER
    _WORKER_SOLVER = solver
    try:  # planners are numpy/Python; keep any torch use single-threaded
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover
        pass


def _worker_solve(job: tuple[int, Instance]) -> tuple[int, Plan]:
    n, inst = job
    return n, _solve_guarded(_WORKER_SOLVER, inst)


@dataclass
class EvaluationResult:
    """Output of :func:`run_solver`.

    Attributes:
        solutions: the solution set ``TensorDict [N]`` (DESIGN §2).
        rows: one metrics dict per instance (:data:`~maif.data.solutions.METRIC_COLUMNS`).
        plans: the raw :class:`~maif.planners.common.Plan` per instance.
        statuses: counts of ``solved``, ``failed``, ``timeout``, ``error`` and ``invalid``.

    Example:
        >>> from maif.envs.grid import parse_map
        >>> from maif.data import make_instance_set
        >>> from maif.planners.swarm import SWARM
        >>> res = run_solver(SWARM(), make_instance_set(**parse_map("a.A")), progress=False)
        >>> res.statuses, res.summary["success_rate"]
        ({'solved': 1}, 1.0)
    """

    solutions: TensorDict
    rows: list[dict]
    plans: list[Plan]
    statuses: dict[str, int] = field(default_factory=dict)

    @property
    def summary(self) -> dict:
        out = summarize(self.rows)
        out["statuses"] = dict(self.statuses)
        return out


def _plan_all(solver, insts: list[Instance], td: TensorDict, workers: int, progress: bool):
    N = len(insts)
    if hasattr(solver, "solve_set"):
        plans = list(solver.solve_set(td))
        if len(plans) != N:
            raise ValueError(f"solve_set returned {len(plans)} plans for {N} instances")
        return plans
    from tqdm.auto import tqdm

    bar = tqdm(
        total=N,
        desc=f"evaluate {getattr(solver, 'name', type(solver).__name__)}",
        disable=not progress,
        file=sys.stderr,
    )
    plans: list[Plan | None] = [None] * N
    if workers <= 1 or N <= 1 or not getattr(solver, "parallel", True):
        for n, inst in enumerate(insts):
            plans[n] = _solve_guarded(solver, inst)
            bar.update(1)
    else:
        method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
        ctx = mp.get_context(method)
        with ctx.Pool(min(workers, N), initializer=_worker_init, initargs=(solver,)) as pool:
            for n, plan in pool.imap_unordered(_worker_solve, list(enumerate(insts))):
                plans[n] = plan
                bar.update(1)
    bar.close()
    return plans


def run_solver(
    solver,
    instances: TensorDict,
    workers: int = 1,
    progress: bool = True,
) -> EvaluationResult:
    """Plan, validate and score every instance of a set.

    Args:
        solver: an object with ``solve(Instance) -> Plan`` (or ``solve_set``).
        instances: an instance set ``TensorDict [N]``.
        workers: worker processes for per-instance solvers (``1``: in this process).
        progress: show a tqdm progress bar on stderr.
    """
    if int(workers) < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    N = instances.batch_size[0]
    insts = [Instance.from_tensordict(instances, n) for n in range(N)]
    plans = _plan_all(solver, insts, instances, int(workers), progress)
    paths, makespans, runtimes, rows = [], [], [], []
    statuses: Counter[str] = Counter()
    for n, (inst, plan) in enumerate(zip(insts, plans, strict=True)):
        row = {c: float("nan") for c in METRIC_COLUMNS}
        row["success"] = 0.0
        row["runtime_s"] = float(plan.runtime_s)
        status = plan.status if plan.paths is not None or plan.status != "solved" else "failed"
        if plan.success:
            try:
                m = validate_solution(inst, plan.paths)
            except InvalidSolutionError as err:
                log.error(
                    "instance %d: %s returned an invalid plan: %s",
                    n,
                    getattr(solver, "name", "solver"),
                    err,
                )
                status = "invalid"
            else:
                T = int(m["makespan"])
                row.update({k: m[k] for k in m if k in row})
                paths.append(plan.paths[:, : T + 1])
                makespans.append(T)
                runtimes.append(plan.runtime_s)
                rows.append(row)
                statuses["solved"] += 1
                continue
        if status == "error":
            log.error("instance %d: solver crashed: %s", n, plan.message)
        else:
            log.debug("instance %d: %s (%s)", n, status, plan.message)
        statuses[status] += 1
        paths.append(None)
        makespans.append(-1)
        runtimes.append(plan.runtime_s)
        rows.append(row)
    M = int(instances["starts"].shape[1])
    td = make_solution_set(paths, M, makespans, runtimes, starts=instances["starts"])
    return EvaluationResult(td, rows, plans, dict(statuses))


def evaluate_to_dir(
    solver, instances: TensorDict, out: str | Path, workers: int = 1, progress: bool = True
) -> EvaluationResult:
    """:func:`run_solver` then write the solution set, ``metrics.csv`` and ``summary.json``."""
    res = run_solver(solver, instances, workers=workers, progress=progress)
    save_solutions(res.solutions, out, res.rows)
    # add the status counts and the solver name to summary.json
    summary_path = Path(out) / "summary.json"
    summary = res.summary
    summary["solver"] = getattr(solver, "name", type(solver).__name__)
    summary_path.write_text(json.dumps(summary, indent=2))
    mean = summary.get("makespan")
    log.info(
        "%s: success %.3f over %d instances; makespan %s, F_avg %s (means over successes)",
        summary["solver"],
        summary["success_rate"],
        summary["num_instances"],
        "n/a" if mean is None else f"{mean:.2f}",
        "n/a" if summary.get("F_avg") is None else f"{summary['F_avg']:.2f}",
    )
    return res
