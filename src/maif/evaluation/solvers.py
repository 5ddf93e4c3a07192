"""The solver registry: name -> factory taking the ``solver.*`` options.

A solver is any object with ``solve(instance: Instance) -> Plan`` (the
:class:`~maif.solvers.protocol.Solver` protocol of :mod:`maif.solvers.protocol`). Solvers that
plan a whole set at once (a batched learned policy) may instead or also define
``solve_set(instances: TensorDict) -> list[Plan]`` (:class:`~maif.solvers.protocol.SetSolver`);
the runner then calls it instead of planning instance by instance in worker processes. A
class attribute ``parallel = False`` keeps a per-instance solver in the main process (its time
limit is then held by the runner's alarm alone, not by killing a worker; see
:mod:`maif.evaluation.runner`).
Solvers registered in a test or a script work in the workers too: they are forked from the
process that registered them (spawned, with a picklable solver, where ``fork`` is missing).

The built-in centralized planners (``spp``, ``swarm``, ``jsa``) are registered lazily by import
path. Other solvers register themselves, e.g. the learned MFC-EQ solver::

    from maif.evaluation.solvers import register_solver
    register_solver("mfceq", make_mfceq_solver, options=("checkpoint", "preference", ...))

or by import path (``"package.module:factory"``), which is only imported when used; add such a
line to :data:`BUILTIN_SOLVERS` to make ``maif evaluate solver=NAME`` find it without an import.

Example:
    >>> from maif.evaluation.solvers import available_solvers, make_solver
    >>> "spp" in available_solvers()
    True
    >>> make_solver("spp", lam=0.3).lam
    0.3
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass

__all__ = [
    "BUILTIN_SOLVERS",
    "SolverSpec",
    "available_solvers",
    "make_solver",
    "register_solver",
]


@dataclass(frozen=True)
class SolverSpec:
    """A registered solver.

    Attributes:
        name: the ``solver=`` value.
        factory: a callable taking the options as keywords, or an import path
            ``"module:attribute"`` resolved on first use.
        options: accepted option names (``solver.KEY``); empty = whatever the factory takes.
        help: one line for error messages and ``--help``.

    Example:
        >>> SolverSpec("spp", "maif.planners.spp:SPP").resolve().__name__
        'SPP'
    """

    name: str
    factory: Callable | str
    options: tuple[str, ...] = ()
    help: str = ""

    def resolve(self) -> Callable:
        if callable(self.factory):
            return self.factory
        module, _, attr = self.factory.partition(":")
        try:
            return getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as err:
            raise ValueError(
                f"solver {self.name!r}: cannot import {self.factory!r}: {err}"
            ) from err


#: Solvers known without importing anything: name -> spec.
BUILTIN_SOLVERS: dict[str, SolverSpec] = {
    "spp": SolverSpec(
        "spp",
        "maif.planners.spp:SPP",
        ("lam", "priority", "max_t", "time_limit_s", "deviation", "backend"),
        "scalarized prioritized planning (lam in [0, 1])",
    ),
    "swarm": SolverSpec(
        "swarm",
        "maif.planners.swarm:SWARM",
        ("w", "time_limit_s", "cbs_time_limit_s", "cbs_max_nodes"),
        "SWARM-MAPF (allowance w >= 1)",
    ),
    "jsa": SolverSpec(
        "jsa",
        "maif.planners.jsa:JSA",
        ("epsilon", "time_limit_s", "max_agents"),
        "joint-state A* with focal search (epsilon >= 1; few agents)",
    ),
    "mfceq": SolverSpec(
        "mfceq",
        "maif.solvers.learned:MFCEQSolver",
        (
            "checkpoint",
            "preference",
            "mix_lambda",
            "beta",
            "seed",
            "max_steps",
            "batch_size",
            "device",
            "time_limit_s",
            "shield",
            "escape",
            "escape_beta",
        ),
        "the learned MFC-EQ policy at preference lam (solver.preference in [0, 1]), or at the "
        "preference that minimises MIX(mu) (solver.mix_lambda=mu; calibrated or analytic); "
        "Boltzmann with solver.beta (default 50), greedy with solver.beta=null; "
        "solver.shield=pibt executes it through the CS-PIBT collision shield, solver.escape=K "
        "with the stall escape (patience K, solver.escape_beta=2)",
    ),
}

_REGISTRY: dict[str, SolverSpec] = dict(BUILTIN_SOLVERS)


def register_solver(
    name: str,
    factory: Callable | str,
    options: Sequence[str] = (),
    help: str = "",
    overwrite: bool = False,
) -> SolverSpec:
    """Register a solver factory under ``name`` (``ValueError`` if taken, unless
    ``overwrite``)."""
    if not name or not name.replace("_", "").isalnum():
        raise ValueError(f"solver names are alphanumeric, got {name!r}")
    if name in _REGISTRY and not overwrite:
        raise ValueError(f"solver {name!r} is already registered")
    spec = SolverSpec(name, factory, tuple(options), help)
    _REGISTRY[name] = spec
    return spec


def available_solvers() -> list[str]:
    """The registered solver names, sorted."""
    return sorted(_REGISTRY)


def make_solver(name: str, **options):
    """Build solver ``name`` with its options.

    Raises:
        ValueError: an unknown solver (the message lists the known ones), an unknown option
            (the message lists the accepted ones), or a bad option value (from the factory).
    """
    spec = _REGISTRY.get(name)
    if spec is None:
        known = ", ".join(available_solvers())
        raise ValueError(f"unknown solver {name!r}; known solvers: {known}")
    if spec.options:
        bad = sorted(set(options) - set(spec.options))
        if bad:
            raise ValueError(
                f"solver {name!r} has no option(s) {bad}; accepted: {list(spec.options)}"
            )
    factory = spec.resolve()
    try:
        return factory(**options)
    except TypeError as err:
        raise ValueError(f"solver {name!r}: bad options {options}: {err}") from err
