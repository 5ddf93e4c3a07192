"""The solver protocol, the solution validator and the learned solver.

- :mod:`maif.solvers.protocol`: :class:`Instance`, :class:`Plan`, the :class:`Solver` /
  :class:`SetSolver` protocols that ``maif evaluate`` runs, and the deadline helpers
  (:class:`Deadline`, :func:`run_planner`) that solvers may use.
- :mod:`maif.solvers.validate`: :func:`validate_solution`, which checks every plan against
  DESIGN §1 and scores it.
- :mod:`maif.solvers.graph`: :class:`GridGraph`, the flat-cell graph of an instance's map.
- :mod:`maif.solvers.rollout`: :func:`~maif.solvers.rollout.policy_rollout` (alias
  ``greedy_rollout``), a batched rollout of a Q-network over an instance set.
- :mod:`maif.solvers.learned`: :class:`~maif.solvers.learned.MFCEQSolver`
  (``solver=mfceq``) and :func:`~maif.solvers.learned.load_policy_network`.
- :mod:`maif.solvers.shield`: :func:`~maif.solvers.shield.cs_pibt`, the CS-PIBT
  execution-time collision shield of the learned solver (``solver.shield=pibt``).
- :mod:`maif.solvers.escape`: :class:`~maif.solvers.escape.StallEscape`, the learned
  solver's execution-time stall escape (``solver.escape=K``).

This package exports the protocol, the validator and the graph; the rollout and the learned
solver are imported from their modules, as they import TorchRL, which the planners and the
evaluator do not need. The centralized planners live in :mod:`maif.planners`; nothing here
imports them.

Example:
    >>> import numpy as np
    >>> from maif.solvers import Instance, Plan, validate_solution
    >>> inst = Instance.from_map("a.A")
    >>> plan = Plan(np.array([[[0, 0], [0, 1], [0, 2]]]))
    >>> plan.success, validate_solution(inst, plan.paths)["makespan"]
    (True, 2.0)
"""

from __future__ import annotations

from maif.solvers.graph import GridGraph
from maif.solvers.protocol import (
    Deadline,
    Instance,
    Plan,
    PlannerTimeoutError,
    SetSolver,
    Solver,
    plan_with_switch,
    run_planner,
)
from maif.solvers.validate import InvalidSolutionError, check_paths, validate_solution

__all__ = [
    "Deadline",
    "GridGraph",
    "Instance",
    "InvalidSolutionError",
    "Plan",
    "PlannerTimeoutError",
    "SetSolver",
    "Solver",
    "check_paths",
    "plan_with_switch",
    "run_planner",
    "validate_solution",
]
