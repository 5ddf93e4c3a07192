"""Run any registered solver on an instance set and score it (``maif evaluate``).

Example:
    >>> from maif.evaluation import available_solvers
    >>> {"spp", "swarm", "jsa"} <= set(available_solvers())
    True
"""

from __future__ import annotations

from maif.evaluation.runner import EvaluationResult, evaluate_to_dir, run_solver
from maif.evaluation.solvers import (
    BUILTIN_SOLVERS,
    SolverSpec,
    available_solvers,
    make_solver,
    register_solver,
)

__all__ = [
    "BUILTIN_SOLVERS",
    "EvaluationResult",
    "SolverSpec",
    "available_solvers",
    "evaluate_to_dir",
    "make_solver",
    "register_solver",
    "run_solver",
]
