"""``maif demonstrate``: write a demonstration set (DESIGN §2) from planner plans.

Usage (``key=value`` arguments, as ``maif evaluate``)::

    maif demonstrate instances=DIR out=DIR [solutions=DIR[,DIR...]] [solvers=SPEC[,SPEC...]]
        [solver.KEY=VALUE ...] [experiment=NAME] [fov=9] [max_steps=256] [gamma=0.95]
        [preferences=[0.0,0.1,...,1.0]] [copies=each|once] [workers=1] [limit=N]
        [batch_size=32] [progress=true|false] [overwrite=false]

Sources (at least one; all of the same instance set, in this order):

* ``solutions=DIR1,DIR2`` — solution sets written by ``maif evaluate`` (any solver: ``spp``,
  ``swarm``, ``jsa``, ``mfceq`` or a registered one);
* ``solvers="swarm(w=1.0),swarm(w=1.2),spp(lam=0.5)"`` — registered solvers this command runs
  through the evaluation runner: ``NAME`` or ``NAME(KEY=VALUE,...)``, comma-separated (quote the
  argument for the shell; ``[...]`` around the list is allowed). ``solver.KEY=VALUE`` is given to
  every solver of the list (an option one of them does not accept is an error); a spec's own
  options win. ``workers`` runs a per-instance solver in that many processes.

Replay and labels: every successful plan is replayed through ``MAiFEnv`` with ``fov`` and
``max_steps`` (default: the training defaults, or those of the preset ``experiment=NAME``, which
also gives ``gamma`` and the stored keys); the rows hold the trainer's transition keys plus
``"preference"`` and ``"demo"``. For each instance and each ``lam`` of ``preferences`` the plan
with the largest ``omega^T G`` (``G = sum_t gamma^t sum_j r^j_t``) is stored with that preference
(once per preference it wins; ``copies=once`` stores it once, with the lower middle of the
preferences it wins, up to 11x smaller). ``limit`` keeps the first ``N`` instances.
``demos.json`` beside the shards records the sources, the instance set, the rule and how often
each source won. The output follows the rule of every maif writer (``maif.data.output``): never
an input, a non-empty ``out`` only with ``overwrite=true``, renamed into place when complete.

Example:
    >>> import tempfile
    >>> from maif.envs.grid import parse_map
    >>> from maif.data.instances import make_instance_set, save_instances
    >>> with tempfile.TemporaryDirectory() as src, tempfile.TemporaryDirectory() as dst:
    ...     _ = save_instances(make_instance_set(**parse_map("ab..\\n....\\nAB..")), src)
    ...     demonstrate_main([f"instances={src}", f"out={dst}", "solvers=swarm,spp(lam=1.0)",
    ...                       "preferences=[0.0,1.0]", "progress=false"])
    0
"""

from __future__ import annotations

import logging

from maif.data.demonstrations import (
    DEFAULT_PREFERENCES,
    _split_top,
    default_transition_keys,
    make_demonstrations,
    parse_solver_specs,
)

__all__ = ["HELP", "demonstrate_main", "parse_arguments"]

log = logging.getLogger(__name__)

_TOP = {
    "overwrite",
    "instances",
    "out",
    "solutions",
    "solvers",
    "experiment",
    "model.still_steps",
    "fov",
    "max_steps",
    "gamma",
    "preferences",
    "copies",
    "workers",
    "limit",
    "batch_size",
    "progress",
}


def HELP():  # noqa: N802 - the command's help, as maif.cli reads it
    from maif.cli import REQUIRED, CommandHelp

    return CommandHelp(
        usage="demonstrate instances=DIR out=DIR [solutions=DIR,...] [solvers=SPEC,...] "
        "[key=value ...]",
        purpose="Replay solver plans through MAiFEnv into a demonstration set (DESIGN §2): "
        "TensorDict shards holding the trainer's transition keys plus 'preference' and 'demo'. "
        "For each instance and preference lam the plan with the largest omega^T G is the "
        "demonstration; demos.json records the sources, the rule and who won.",
        keys=[
            ("instances", REQUIRED, "instance set directory"),
            ("out", REQUIRED, "dataset directory to write"),
            ("solutions", None, "solution sets of maif evaluate (comma-separated)"),
            ("solvers", None, "solvers to run: NAME or NAME(KEY=VALUE,...), comma-separated"),
            ("solver.KEY", "-", "an option given to every solver of solvers="),
            ("experiment", None, "take fov / max_steps / gamma / keys from a training preset"),
            (
                "model.still_steps",
                0,
                "the trained network's model.still_steps: > 0 stores the stall counters it reads",
            ),
            ("fov", 9, "field of view of the replay env"),
            ("max_steps", 256, "step limit (longer plans are not candidates)"),
            ("gamma", 0.95, "discount of the returns that label the plans"),
            ("preferences", "[0.0,0.1,...,1.0]", "the lam grid of the labels"),
            ("copies", "each", "each: a plan once per preference it wins; once: once"),
            ("workers", 1, "processes for per-instance solvers"),
            ("limit", None, "only the first N instances"),
            ("batch_size", 32, "instances replayed together"),
            ("progress", True, "show a progress bar"),
            ("overwrite", False, "replace a non-empty out (atomically, once complete)"),
        ],
        examples=[
            "maif demonstrate instances=sets/32x32_m10 out=demos/32x32_m10 "
            'solvers="swarm(w=1.0),spp(lam=0.5)" workers=2 experiment=default'
        ],
        notes="At least one of solutions= / solvers= is needed; all sources must be of the "
        "same instance set.",
    )


_RAW = {"solutions", "solvers", "instances", "out", "experiment", "copies"}  # kept as strings


def parse_arguments(argv: list[str]) -> tuple[dict, dict]:
    """Split ``key=value`` arguments into settings and the shared ``solver.*`` options.

    Example:
        >>> parse_arguments(["solvers=swarm(w=1.2),spp", "solver.time_limit_s=60", "fov=7"])
        ({'solvers': 'swarm(w=1.2),spp', 'fov': 7}, {'time_limit_s': 60})
    """
    from maif.cli import parse_key_values

    return parse_key_values(argv, sorted(_TOP), raw_keys=sorted(_RAW))


def _list(raw: str) -> list[str]:
    raw = raw.strip()
    if raw.startswith("[") and raw.endswith("]"):
        raw = raw[1:-1]
    return _split_top(raw)


def demonstrate_main(argv: list[str]) -> int:
    """Entry point of ``maif demonstrate``; returns the exit code (errors raise ``ValueError``)."""
    from maif.cli import is_help, print_help

    if is_help(argv):
        return print_help("demonstrate")
    top, shared = parse_arguments(argv)
    missing = [k for k in ("instances", "out") if k not in top]
    if missing or not ({"solutions", "solvers"} & set(top)):
        raise ValueError(
            f"missing {missing or ['solutions= or solvers=']}; usage: maif demonstrate "
            "instances=DIR out=DIR [solutions=DIR,...] [solvers=NAME(KEY=VALUE,...),...] "
            "(see maif demonstrate --help)"
        )
    solvers = [  # a spec's own options first (and winning), then the shared ones
        (name, {**opts, **{k: v for k, v in shared.items() if k not in opts}})
        for name, opts in parse_solver_specs(top.get("solvers", ""))
    ]
    if shared and not solvers:
        raise ValueError(f"solver.* options {sorted(shared)} given without solvers=")
    keys = None
    fov = top.get("fov")
    max_steps = top.get("max_steps")
    gamma = top.get("gamma")
    still = top.get("model.still_steps")
    if top.get("experiment") or still is not None:
        from maif.trainers.cli import load_config

        overrides = [f"experiment={top['experiment']}"] if top.get("experiment") else []
        if still is not None:
            overrides.append(f"model.still_steps={still}")
        cfg = load_config(overrides)
        if top.get("experiment"):
            fov = cfg.env.fov if fov is None else fov
            max_steps = cfg.env.max_steps if max_steps is None else max_steps
            gamma = cfg.loss.gamma if gamma is None else gamma
        keys = default_transition_keys(cfg)
    preferences = top.get("preferences", DEFAULT_PREFERENCES)
    if isinstance(preferences, (int, float)):
        preferences = [preferences]
    if not isinstance(preferences, (list, tuple)):
        raise ValueError(f"preferences must be a list of lam in [0, 1], got {preferences!r}")
    limit = top.get("limit")
    info = make_demonstrations(
        top["instances"],
        top["out"],
        solutions=_list(top.get("solutions", "")),
        solvers=solvers,
        fov=fov,
        max_steps=max_steps,
        gamma=gamma,
        preferences=preferences,
        keys=keys,
        copies=top.get("copies", "each"),
        batch_size=int(top.get("batch_size", 32)),
        workers=int(top.get("workers", 1)),
        limit=None if limit is None else int(limit),
        progress=bool(top.get("progress", True)),
        overwrite=bool(top.get("overwrite", False)),
    )
    counts = info["counts"]
    log.info(
        "%d demonstration rows for %d of %d instances in %s; wins per preference: %s",
        counts["transitions"],
        counts["instances_with_demo"],
        counts["instances"],
        top["out"],
        {lam: {k: v for k, v in row.items() if v} for lam, row in info["wins"].items()},
    )
    return 0
