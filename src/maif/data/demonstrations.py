"""Demonstration sets (DESIGN §2): solver plans replayed through ``MAiFEnv`` as buffer rows.

:func:`make_demonstrations` takes one or several *sources* of plans for the same instance set
(solution sets on disk or in memory, from any solver; or solvers it runs itself through the
evaluation runner), replays every successful plan through :class:`~maif.envs.MAiFEnv` with the
training ``fov`` / ``max_steps``, labels each instance's plans with preferences by the rule
below, and writes the chosen transitions with :class:`~maif.data.trajectories.TransitionWriter`
(``shard_NNNNNN/`` memmaps) plus ``demos.json``.

**Rows.** Every row is built from the env's own ``env.step`` output on the plan's joint action
and selected with the keys the trainer stores (:func:`transition_keys`: the loss's
``in_keys`` plus ``("next", "truncated")``, exactly as ``MFCEQTrainer`` selects a collected
batch), so a demonstration row has the same keys, shapes, dtypes and ``"next"`` layout as a
collected one, and a key a future env or loss adds flows through with no change here. On top
of them a row holds ``"preference"`` ``[2]`` float32 = the preference the plan is labelled for
(also ``("next", "preference")`` when the selection holds it) and ``"demo"`` ``[1]`` bool
(True). A collected row shares one storage with demonstration rows once it has
``"demo" = False`` (TensorDict storages need the same keys in every row).

**Replay.** All plans of a batch of instances (every source) run in one batched env, one
``env.step`` per time step for the whole batch. A plan must re-execute exactly under DESIGN §1:
it must start at the instance's starts, move at most one cell per step, land where the env
puts every agent after every step, and make the env terminate exactly at its makespan;
anything else is a ``ValueError`` naming the instance, the source, the agent and the step.
Plans whose makespan exceeds ``max_steps`` cannot terminate within the training horizon: they
are no candidates (counted as ``too_long`` in ``demos.json`` and logged), like failed plans.

**Labelling rule.** For each instance, every candidate plan ``k`` gets its discounted vector
return from the replay, ``G_k = sum_t gamma^t sum_j r^j_t`` (the env's reward vector summed over
the team, ``t = 0`` for the first transition; ``gamma`` = the learner's discount,
``TrainConfig().loss.gamma``). For each preference ``omega = (lam, 1 - lam)`` of the grid
(default ``lam = 0.0, 0.1, ..., 1.0``) the plan with the largest ``omega^T G_k`` is the
demonstration for ``omega`` (exact ties: the first source in the order given). Each winning
plan's transitions are stored **once per preference it wins**, with that preference: the rows
are the literal ``(s, a, omega)`` triples a DQfD-style margin loss and an envelope TD target
read, and sampling stays uniform over (preference, transition) pairs. The price is storage: a
plan that wins all 11 grid preferences is stored 11 times (``demos.json`` gives both the row
count and the distinct plan transitions; about 14 KB per row at 10 agents, see
``benchmarks/README.md``). ``copies="once"`` stores each winning plan once instead, labelled
with the (lower) middle preference of those it wins; a coarser ``preferences`` grid also
shrinks the set. Since ``omega^T G`` is linear in ``lam``, each plan wins a contiguous range of
the grid.

Example:
    >>> import tempfile
    >>> from maif.data.instances import make_instance_set
    >>> from maif.data.trajectories import load_transitions
    >>> from maif.envs.grid import parse_map
    >>> inst = make_instance_set(**parse_map('''
    ...     ab.
    ...     ...
    ...     AB.
    ... '''))
    >>> with tempfile.TemporaryDirectory() as d:
    ...     info = make_demonstrations(inst, d, solvers=["spp"], preferences=[0.0, 1.0])
    ...     rows = load_transitions(d)
    >>> info["counts"]["transitions"], rows["demo"].all().item(), rows["preference"][0].tolist()
    (4, True, [0.0, 1.0])
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import torch
import yaml
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey

from maif.data.instances import load_instances, validate_instances
from maif.data.output import check_output_dir, prepare_output_dir
from maif.data.solutions import load_solutions, validate_solution_set
from maif.data.trajectories import TransitionWriter

if TYPE_CHECKING:
    from torchrl.envs import Transform

__all__ = [
    "COPIES",
    "DEFAULT_PREFERENCES",
    "DEMO_KEY",
    "LABEL_RULE",
    "PREFERENCE_KEY",
    "PlanReplay",
    "DemoSource",
    "default_transition_keys",
    "label_preferences",
    "make_demonstrations",
    "parse_solver_specs",
    "replay_plans",
    "transition_keys",
]

log = logging.getLogger(__name__)

#: Key of the demonstration flag ``[n, 1]`` bool.
DEMO_KEY = "demo"
#: Key of the preference ``[n, 2]`` float32 a row is labelled for.
PREFERENCE_KEY = "preference"
#: The default grid of ``lam``: ``0.0, 0.1, ..., 1.0``.
DEFAULT_PREFERENCES: tuple[float, ...] = tuple(round(0.1 * i, 10) for i in range(11))
#: The labelling rule, as recorded in ``demos.json``.
LABEL_RULE = (
    "per instance and preference omega = (lam, 1 - lam): the candidate plan with the largest "
    "omega^T G, G = sum_t gamma^t sum_j r^j_t (the replayed env reward vector summed over the "
    "team); ties go to the first source"
)
#: How the winners are stored, as recorded in ``demos.json``.
COPIES = {
    "each": "a winning plan's transitions are stored once per preference it wins, with it",
    "once": "a winning plan's transitions are stored once, with the lower middle of the "
    "preferences it wins",
}


# ---------------------------------------------------------------------------------- keys
def transition_keys(loss) -> list[NestedKey]:
    """The keys a trainer stores per transition: ``loss.in_keys`` + ``("next", "truncated")``.

    This is ``MFCEQTrainer``'s selection of a collected batch, so rows selected with it sit in
    the trainer's replay buffer.
    """
    return list(dict.fromkeys([*loss.in_keys, ("next", "truncated")]))


def default_transition_keys(cfg=None) -> list[NestedKey]:
    """:func:`transition_keys` of the loss the trainer builds from ``cfg`` (a ``TrainConfig``;
    default ``TrainConfig()``).

    Example:
        >>> keys = default_transition_keys()
        >>> ("agents", "action") in keys, ("next", "agents", "reward") in keys
        (True, True)
    """
    from maif.trainers import builders
    from maif.trainers.config import TrainConfig

    cfg = TrainConfig() if cfg is None else cfg
    loss = builders.make_loss(builders.make_value_network(cfg.model, cfg.env.fov), cfg.loss)
    return [_flat(key) for key in transition_keys(loss)]


def _flat(key: NestedKey) -> NestedKey:
    """``("next", ("agents", "x"))`` -> ``("next", "agents", "x")``; ``("a",)`` -> ``"a"``."""
    if isinstance(key, str):
        return key
    flat: tuple = ()
    for part in key:
        sub = _flat(part)
        flat += (sub,) if isinstance(sub, str) else sub
    return flat[0] if len(flat) == 1 else flat


def _train_defaults() -> tuple[int, int, float]:
    from maif.trainers.config import TrainConfig

    cfg = TrainConfig()
    return cfg.env.fov, cfg.env.max_steps, cfg.loss.gamma


# ---------------------------------------------------------------------------------- sources
@dataclass
class DemoSource:
    """One source of plans: a solution set ``[N]`` and where it came from.

    Attributes:
        label: the name ``demos.json`` counts its wins under (unique per call).
        solutions: the solution set (DESIGN §2).
        solver: the solver name, if known.
        options: the solver options, if known.
        path: the solution set directory, if it was read from disk.
        statuses: the runner's status counts, when this call ran the solver.
    """

    label: str
    solutions: TensorDict
    solver: str | None = None
    options: dict = field(default_factory=dict)
    path: str | None = None
    statuses: dict | None = None


def _split_top(text: str) -> list[str]:
    """Split at commas outside parentheses and brackets."""
    parts, depth, cur = [], 0, ""
    for ch in text:
        if ch in "([":
            depth += 1
        elif ch in ")]":
            depth -= 1
            if depth < 0:
                raise ValueError(f"unbalanced brackets in {text!r}")
        if ch == "," and depth == 0:
            parts.append(cur.strip())
            cur = ""
        else:
            cur += ch
    if depth:
        raise ValueError(f"unbalanced brackets in {text!r}")
    parts.append(cur.strip())
    return [p for p in parts if p]


def _scalar(raw: str):
    try:
        return yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError:
        return raw


def parse_solver_specs(text: str | Sequence[str]) -> list[tuple[str, dict]]:
    """Parse ``"swarm(w=1.0),swarm(w=1.2,time_limit_s=60),spp"`` into ``(name, options)``.

    One spec is ``NAME`` or ``NAME(KEY=VALUE,...)``; specs are separated by commas and may be
    wrapped in ``[...]``; values are YAML scalars (``1.0`` float, ``null`` None, ``true``).

    Example:
        >>> parse_solver_specs("[swarm(w=1.0), swarm(w=1.2), spp(lam=0.5, time_limit_s=60)]")
        [('swarm', {'w': 1.0}), ('swarm', {'w': 1.2}), ('spp', {'lam': 0.5, 'time_limit_s': 60})]
    """
    if not isinstance(text, str):
        items = [s for t in text for s in parse_solver_specs(str(t))]
        return items
    text = text.strip()
    if text.startswith("[") and text.endswith("]"):
        text = text[1:-1]
    out = []
    for spec in _split_top(text):
        name, sep, rest = spec.partition("(")
        name = name.strip()
        if not name.replace("_", "").isalnum():
            raise ValueError(f"bad solver spec {spec!r}: expected NAME or NAME(KEY=VALUE,...)")
        opts: dict = {}
        if sep:
            if not rest.endswith(")"):
                raise ValueError(f"bad solver spec {spec!r}: missing ')'")
            for item in _split_top(rest[:-1]):
                key, eq, raw = item.partition("=")
                if not eq or not key.strip():
                    raise ValueError(f"bad option {item!r} in solver spec {spec!r}: use KEY=VALUE")
                opts[key.strip()] = _scalar(raw.strip())
        out.append((name, opts))
    return out


def _spec_label(name: str, opts: Mapping) -> str:
    if not opts:
        return name
    return f"{name}({','.join(f'{k}={v}' for k, v in opts.items())})"


def _solution_source(item, i: int, num_instances: int, limit: int | None) -> DemoSource:
    label = None
    if isinstance(item, tuple):
        label, item = item
    if isinstance(item, (str, Path)):
        td, _, summary = load_solutions(item)
        src = DemoSource(
            label or str(item),
            td,
            solver=summary.get("solver"),
            options=dict(summary.get("options") or {}),
            path=str(Path(item).resolve()),
        )
    elif isinstance(item, TensorDictBase):
        validate_solution_set(item)
        src = DemoSource(label or f"solutions[{i}]", item.to_tensordict())
    else:
        raise ValueError(
            f"solutions[{i}] must be a solution set directory, a TensorDict or (label, either), "
            f"got {type(item).__name__}"
        )
    if src.solutions.shape[0] != num_instances:
        raise ValueError(
            f"source {src.label!r} has {src.solutions.shape[0]} plans for {num_instances} instances"
        )
    if limit is not None:
        src.solutions = src.solutions[: int(limit)]
    return src


def _solver_sources(specs, instances, workers, progress) -> list[DemoSource]:
    from maif.evaluation.runner import run_solver
    from maif.evaluation.solvers import make_solver

    out = []
    for spec in specs:
        if isinstance(spec, str):
            pairs = parse_solver_specs(spec)
        elif isinstance(spec, tuple) and len(spec) == 2 and isinstance(spec[1], Mapping):
            pairs = [(str(spec[0]), dict(spec[1]))]
        else:
            pairs = [(None, spec)]  # a solver object
        for name, opts in pairs:
            if name is None:
                solver = opts
                name = getattr(solver, "name", type(solver).__name__)
                label, opts = name, {}
            else:
                solver = make_solver(name, **opts)
                label = _spec_label(name, opts)
            res = run_solver(solver, instances, workers=workers, progress=progress)
            log.info("%s: solved %s of %d instances", label, res.statuses, instances.shape[0])
            out.append(
                DemoSource(label, res.solutions, name, dict(opts), statuses=dict(res.statuses))
            )
    return out


def _check_matches(src: DemoSource, instances: TensorDict) -> None:
    sol, N, M = src.solutions, instances.shape[0], instances["starts"].shape[1]
    if sol.shape[0] != N:
        raise ValueError(f"source {src.label!r} has {sol.shape[0]} plans for {N} instances")
    if sol["paths"].shape[1] != M:
        raise ValueError(
            f"source {src.label!r} plans {sol['paths'].shape[1]} agents, the instances have {M}"
        )


# ---------------------------------------------------------------------------------- replay
@dataclass
class PlanReplay:
    """Output of :func:`replay_plans` for ``B`` plans.

    Attributes:
        transitions: the selected env step outputs ``[B, T]`` (``T`` = the longest plan);
            row ``(b, t)`` is meaningful for ``t < lengths[b]``.
        lengths: ``[B]`` int64, each plan's makespan (its number of transitions).
        returns: ``[B, 2]`` float64, ``sum_t gamma^t sum_j r^j_t`` over the plan.
    """

    transitions: TensorDict
    lengths: torch.Tensor
    returns: torch.Tensor


def _plan_actions(paths: torch.Tensor, lengths: torch.Tensor, names: Sequence[str]):
    """Action indices ``[B, M, T]`` of paths ``[B, M, T+1, 2]`` (a bad move raises)."""
    from maif.envs.dynamics import ACTION_DELTAS

    # action of a move (dr, dc) at (dr + 1) * 3 + (dc + 1); -1: not a 4-neighbour move or wait
    table = torch.full((9,), -1, dtype=torch.int64)
    for a, (dr, dc) in enumerate(ACTION_DELTAS.tolist()):
        table[(dr + 1) * 3 + dc + 1] = a
    delta = paths[:, :, 1:] - paths[:, :, :-1]
    ok = (delta.abs() <= 1).all(-1)
    code = ((delta[..., 0] + 1) * 3 + delta[..., 1] + 1).clamp(0, 8)
    action = torch.where(ok, table[code], torch.full_like(code, -1))
    T = action.shape[-1]
    active = torch.arange(T)[None, None] < lengths[:, None, None]
    bad = (action < 0) & active
    if bad.any():
        b, i, t = bad.nonzero()[0].tolist()
        raise ValueError(
            f"{names[b]}: agent {i} at step {t} moves {paths[b, i, t].tolist()} -> "
            f"{paths[b, i, t + 1].tolist()}, not a 4-neighbour move or a wait (DESIGN §1)"
        )
    return action.clamp(min=0)


def replay_plans(
    instances: TensorDict,
    paths: torch.Tensor,
    lengths: torch.Tensor,
    *,
    keys: Sequence[NestedKey],
    fov: int = 9,
    max_steps: int = 256,
    gamma: float = 0.95,
    transform: Callable[[], Transform] | None = None,
    names: Sequence[str] | None = None,
) -> PlanReplay:
    """Replay ``B`` plans through one batched ``MAiFEnv`` and check they re-execute exactly.

    Args:
        instances: the instance of each plan, ``TensorDict [B]``.
        paths: ``[B, M, T+1, 2]`` int64 plan positions (padded by repeating the last cell).
        lengths: ``[B]`` makespans (``<= max_steps`` and ``<= T``).
        keys: the keys to keep of each ``env.step`` output (see :func:`transition_keys`).
        fov, max_steps: the env's field of view and horizon (the training ones).
        gamma: discount of the returns.
        transform: builds an extra torchrl transform appended to the replay env (after the
            ``PreferenceTransform`` and the :class:`~maif.envs.StillCounter`, whose stall
            counters ``("agents", "still")`` are kept where ``keys`` list them), as a training
            env would carry it; rows and returns then hold its reward.
        names: one name per plan for error messages (default ``"plan b"``).

    Raises:
        ValueError: a plan that does not start at the instance's starts, moves more than one
            cell, ends up elsewhere than the env puts an agent, or does not make the env
            terminate exactly at its makespan; the message names the plan, agent and step.

    Example:
        >>> from maif.data.instances import make_instance_set
        >>> from maif.envs.grid import parse_map
        >>> inst = make_instance_set(**parse_map("a.A"))
        >>> paths = torch.tensor([[[[0, 0], [0, 1], [0, 2]]]])
        >>> out = replay_plans(inst, paths, torch.tensor([2]), keys=[("agents", "action")])
        >>> out.transitions["agents", "action"].argmax(-1).tolist()  # right, right
        [[[3], [3]]]
        >>> [round(g, 4) for g in out.returns[0].tolist()]  # -0.075 + 0.95 * 3, F = 0
        [2.775, 0.0]
    """
    from torchrl.envs import TransformedEnv
    from torchrl.envs.utils import step_mdp

    from maif.envs import MAiFEnv, PreferenceTransform, StillCounter

    B = instances.shape[0]
    names = list(names) if names is not None else [f"plan {b}" for b in range(B)]
    lengths = torch.as_tensor(lengths, dtype=torch.int64)
    if paths.ndim != 4 or paths.shape[0] != B or paths.shape[-1] != 2:
        raise ValueError(f"paths must be [B={B}, M, T+1, 2], got {tuple(paths.shape)}")
    if bool((lengths > max_steps).any()):
        b = int((lengths > max_steps).nonzero()[0])
        raise ValueError(f"{names[b]}: makespan {int(lengths[b])} exceeds max_steps={max_steps}")
    T = int(lengths.max()) if B else 0
    if T + 1 > paths.shape[2]:
        raise ValueError(f"paths hold {paths.shape[2]} steps, a makespan is {T}")
    paths = paths[:, :, : T + 1]
    actions = _plan_actions(paths, lengths, names)
    env = TransformedEnv(
        MAiFEnv(instances=instances, batch_size=[B], fov=fov, max_steps=max_steps),
        PreferenceTransform(lam=0.5),
    )
    env.append_transform(StillCounter())  # stored where the keys ask (model.still_steps > 0)
    if transform is not None:
        env.append_transform(transform())
    td = env.reset()
    start = td["agents", "position"]
    off = (start != paths[:, :, 0]).any(-1)
    if off.any():
        b, i = off.nonzero()[0].tolist()
        raise ValueError(
            f"{names[b]}: agent {i} starts at {paths[b, i, 0].tolist()} in the plan but at "
            f"{start[b, i].tolist()} in the instance"
        )
    keys = list(keys)
    steps = []
    returns = torch.zeros(B, 2, dtype=torch.float64)
    onehot = torch.nn.functional.one_hot(actions, 5)  # [B, M, T, 5] int64, as QValueModule
    for t in range(T):
        active = t < lengths  # [B]
        td.set(("agents", "action"), onehot[:, :, t])
        td.set("_step", active[:, None])  # finished plans sit out (their rows are cut below)
        td = env.step(td)
        nxt = td.get("next")
        pos = nxt.get(("agents", "position"))
        off = (pos != paths[:, :, t + 1]).any(-1) & active[:, None]
        if off.any():
            b, i = off.nonzero()[0].tolist()
            raise ValueError(
                f"{names[b]}: agent {i} at step {t}: the plan moves it {paths[b, i, t].tolist()}"
                f" -> {paths[b, i, t + 1].tolist()} but MAiFEnv puts it at {pos[b, i].tolist()}"
                " (the plan breaks the step rules of DESIGN §1)"
            )
        term = nxt.get("terminated").reshape(B)
        wrong = active & (term != (lengths == t + 1))
        if wrong.any():
            b = int(wrong.nonzero()[0])
            what = "terminates" if bool(term[b]) else "does not terminate"
            raise ValueError(
                f"{names[b]}: the env {what} after step {t} (t = {t + 1}) but the plan's "
                f"makespan is {int(lengths[b])}"
            )
        team = nxt.get(("agents", "reward")).to(torch.float64).sum(-2)  # [B, 2]
        returns += (gamma**t) * team * active[:, None]
        steps.append(td.select(*keys, strict=False))
        td = step_mdp(td)
    if steps:
        transitions = torch.stack(steps, dim=1)
    else:
        transitions = td.select(*keys, strict=False)[:, None][:, :0]
    return PlanReplay(transitions, lengths, returns)


# ---------------------------------------------------------------------------------- labels
def _omegas(preferences) -> torch.Tensor:
    if isinstance(preferences, torch.Tensor):
        lam = preferences.to(torch.float64)
    else:
        lam = torch.as_tensor(
            [
                float(x) if not isinstance(x, Sequence) else [float(y) for y in x]
                for x in preferences
            ],
            dtype=torch.float64,
        )
    if lam.ndim == 2:  # given as omegas
        if lam.shape[-1] != 2 or not torch.allclose(lam.sum(-1), torch.ones_like(lam[:, 0])):
            raise ValueError("preferences as [P, 2] must be (lam, 1 - lam) rows")
        lam = lam[:, 0]
    if lam.ndim != 1 or lam.numel() == 0:
        raise ValueError(f"preferences must be a non-empty list of lam, got {preferences!r}")
    if ((lam < 0) | (lam > 1) | lam.isnan()).any():
        raise ValueError(f"every preference lam must lie in [0, 1], got {lam.tolist()}")
    return torch.stack([lam, 1 - lam], -1)


def label_preferences(
    returns: torch.Tensor, valid: torch.Tensor, preferences=DEFAULT_PREFERENCES
) -> torch.Tensor:
    """Which plan is the demonstration of each preference: ``argmax_k omega^T G_k``.

    Args:
        returns: ``[S, N, 2]`` vector returns of ``S`` candidate plans of ``N`` instances.
        valid: ``[S, N]`` bool, which plans are candidates.
        preferences: ``P`` values of ``lam`` (or ``[P, 2]`` omegas).

    Returns:
        ``[P, N]`` int64: the winning plan per preference and instance (the first on exact
        ties), ``-1`` where an instance has no candidate.

    Example:
        >>> G = torch.tensor([[[4.0, -5.0]], [[3.0, 0.0]]])  # fast but loose / slow, in shape
        >>> label_preferences(G, torch.ones(2, 1, dtype=torch.bool), [0.0, 0.5, 0.9]).tolist()
        [[1], [1], [0]]
    """
    omega = _omegas(preferences)
    if returns.ndim != 3 or returns.shape[-1] != 2 or valid.shape != returns.shape[:2]:
        raise ValueError(
            f"returns must be [S, N, 2] and valid [S, N], got {tuple(returns.shape)} and "
            f"{tuple(valid.shape)}"
        )
    score = torch.einsum("pk,snk->psn", omega, returns.to(torch.float64))
    score = score.masked_fill(~valid[None], -math.inf)
    best = score.argmax(1)  # first maximum
    return torch.where(valid.any(0)[None], best, torch.full_like(best, -1))


# ---------------------------------------------------------------------------------- dataset
def _key_name(key: NestedKey) -> str | list[str]:
    return key if isinstance(key, str) else list(key)


def make_demonstrations(
    instances: TensorDict | str | Path,
    out: str | Path,
    *,
    solutions: Sequence = (),
    solvers: Sequence = (),
    fov: int | None = None,
    max_steps: int | None = None,
    gamma: float | None = None,
    preferences=DEFAULT_PREFERENCES,
    keys: Sequence[NestedKey] | None = None,
    transform: Callable[[], Transform] | None = None,
    copies: str = "each",
    batch_size: int = 32,
    workers: int = 1,
    limit: int | None = None,
    progress: bool = False,
    overwrite: bool = False,
) -> dict:
    """Write a demonstration set (DESIGN §2) from solution sets and/or solvers it runs.

    Args:
        instances: the instance set (``TensorDict [N]`` or a directory).
        out: the dataset directory (created; must hold no shards or ``demos.json`` yet).

    Keyword Args:
        solutions: solution sets of these instances: directories (``maif evaluate`` output),
            ``TensorDict`` s, or ``(label, either)`` pairs.
        solvers: solvers to run on the instances with the evaluation runner: spec strings
            (``"swarm(w=1.2)"``, see :func:`parse_solver_specs`), ``(name, options)`` pairs, or
            solver objects. Sources are ordered solutions first, then solvers.
        fov, max_steps: the replay env's field of view and horizon (default: the training
            defaults of ``TrainConfig``).
        gamma: discount of the labelling returns (default: ``TrainConfig().loss.gamma``).
        preferences: the grid of ``lam`` to label (default ``0.0, 0.1, ..., 1.0``).
        keys: the keys to store (default :func:`default_transition_keys`, the trainer's);
            ``("agents", "action")`` is always kept. The replay env writes the stall counters
            ``("agents", "still")`` (:class:`maif.envs.StillCounter`), kept where ``keys``
            list them (the keys of a network with ``model.still_steps > 0``).
        transform: builds a torchrl transform appended to every replay env (e.g. the
            training env's reward shaping), see :func:`replay_plans`.
        copies: ``"each"`` (default): a winning plan is stored once per preference it wins;
            ``"once"``: once, with the lower middle of its won preferences (up to ``P`` times
            smaller; see the module docstring).
        batch_size: instances replayed at once (all their sources in one batched env); one
            shard per batch.
        workers: worker processes for the solvers this call runs.
        limit: use only the first ``limit`` instances (and the first ``limit`` plans of every
            solution set).
        progress: show the solvers' progress bars.

    Returns:
        The content of ``demos.json`` (sources, instance set, env, labelling rule, counts,
        wins per preference and source).

    Raises:
        ValueError: no source, a source that does not match the instances, an output
            directory that already holds a dataset, or a plan that does not re-execute
            (see :func:`replay_plans`).
    """
    d_fov, d_steps, d_gamma = _train_defaults()
    fov = d_fov if fov is None else int(fov)
    max_steps = d_steps if max_steps is None else int(max_steps)
    gamma = d_gamma if gamma is None else float(gamma)
    if not 0.0 <= gamma <= 1.0:
        raise ValueError(f"gamma must lie in [0, 1], got {gamma}")
    if int(batch_size) < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    if copies not in COPIES:
        raise ValueError(f"copies must be one of {sorted(COPIES)}, got {copies!r}")
    omega = _omegas(preferences)
    inst_path = None
    if isinstance(instances, (str, Path)):
        inst_path = str(Path(instances).resolve())
        instances = load_instances(instances)
    else:
        validate_instances(instances)
        instances = instances.to_tensordict()
    N_all = instances.shape[0]
    if limit is not None:
        if int(limit) < 1:
            raise ValueError(f"limit must be >= 1, got {limit}")
        instances = instances[: int(limit)]
    out = Path(out)
    if isinstance(solutions, (str, Path, TensorDictBase)):
        solutions = [solutions]
    # the output rule of every maif writer: never an input, never a non-empty dir unless
    # overwrite, renamed into place only when complete (checked before any solver runs)
    read_dirs = [inst_path, *(x for x in solutions if isinstance(x, (str, Path)))]
    check_output_dir(out, inputs=read_dirs, overwrite=overwrite)
    if isinstance(solvers, str):
        solvers = [solvers]
    sources = [_solution_source(item, i, N_all, limit) for i, item in enumerate(solutions)]
    sources += _solver_sources(solvers, instances, int(workers), progress)
    if not sources:
        raise ValueError("no source of plans: give solutions= and/or solvers=")
    labels = [s.label for s in sources]
    if len(set(labels)) != len(labels):
        raise ValueError(f"source labels must be unique, got {labels}")
    for src in sources:
        _check_matches(src, instances)
    keys = [_flat(k) for k in (default_transition_keys() if keys is None else keys)]
    if ("agents", "action") not in keys:
        keys.append(("agents", "action"))
    pref_keys = [k for k in (PREFERENCE_KEY, ("next", PREFERENCE_KEY)) if k in keys]

    N = instances.shape[0]
    success = torch.stack([s.solutions["success"] for s in sources])  # [S, N]
    makespan = torch.stack([s.solutions["makespan"] for s in sources])
    too_long = success & (makespan > max_steps)
    valid = success & ~too_long
    for s, src in enumerate(sources):
        if too_long[s].any():
            log.warning(
                "%s: %d successful plans are longer than max_steps=%d and are not used",
                src.label,
                int(too_long[s].sum()),
                max_steps,
            )
    if not valid.any():
        raise ValueError(
            "no source has a usable plan (successful, makespan <= max_steps="
            f"{max_steps}): "
            + ", ".join(
                f"{src.label}: {int(success[s].sum())} solved, {int(too_long[s].sum())} too long"
                for s, src in enumerate(sources)
            )
        )
    staging = prepare_output_dir(out, inputs=read_dirs, overwrite=overwrite)
    work = staging.tmp
    writer = TransitionWriter(work)
    try:
        out_rows = _write_rows(
            writer,
            sources,
            instances,
            valid,
            makespan,
            omega,
            keys,
            pref_keys,
            batch_size,
            copies,
            dict(fov=fov, max_steps=max_steps, gamma=gamma, transform=transform),
        )
    except BaseException:
        staging.abort()
        raise
    returns, winners, n_rows, n_distinct, n_shards = out_rows
    info = {
        "format": "maif demonstration set",
        "version": 1,
        "instances": {
            "path": inst_path,
            "limit": limit,
            "num_instances": N,
            "map_size": list(instances["grid"].shape[-2:]),
            "num_agents": int(instances["starts"].shape[1]),
            "dynamic": "goals_switch" in instances.keys(),
        },
        "sources": _source_info(sources, success, too_long, valid, returns, winners),
        "env": {
            "fov": fov,
            "max_steps": max_steps,
            "transform": None if transform is None else repr(transform()),
        },
        "labelling": {
            "rule": LABEL_RULE,
            "copies": copies,
            "storage": COPIES[copies],
            "gamma": gamma,
            "preferences": [float(x) for x in omega[:, 0].tolist()],
        },
        "keys": [_key_name(k) for k in keys] + [DEMO_KEY],
        "counts": {
            "instances": N,
            "instances_with_demo": int((winners >= 0).any(0).sum()),
            "instances_without_candidate": int((~valid.any(0)).sum()),
            "transitions": n_rows,
            "distinct_plan_transitions": n_distinct,
            "shards": n_shards,
        },
        "wins": _wins(sources, winners, omega),
    }
    (work / "demos.json").write_text(json.dumps(info, indent=2))
    staging.commit()
    log.info(
        "wrote %d demonstration rows (%d distinct plan transitions) for %d of %d instances to %s",
        n_rows,
        n_distinct,
        info["counts"]["instances_with_demo"],
        N,
        out,
    )
    return info


def _write_rows(
    writer,
    sources,
    instances,
    valid,
    makespan,
    omega,
    keys,
    pref_keys,
    batch_size,
    copies,
    replay_kwargs,
):
    """Replay every candidate batch by batch, label it and write the winners' rows."""
    S, N, P = len(sources), instances.shape[0], omega.shape[0]
    returns = torch.zeros(S, N, 2, dtype=torch.float64)
    winners = torch.full((P, N), -1, dtype=torch.int64)
    n_rows = n_distinct = n_shards = 0
    for i0 in range(0, N, int(batch_size)):
        i1 = min(N, i0 + int(batch_size))
        cand = valid[:, i0:i1].nonzero()  # [K, 2] (source, instance - i0)
        if cand.numel() == 0:
            continue
        src_ids, inst_ids = cand[:, 0], cand[:, 1] + i0
        lengths = makespan[src_ids, inst_ids]
        T1 = int(lengths.max()) + 1
        pairs = list(zip(src_ids.tolist(), inst_ids.tolist(), strict=True))
        paths = torch.stack([_pad(sources[s].solutions["paths"][n], T1) for s, n in pairs])
        names = [f"instance {n} (source {sources[s].label!r})" for s, n in pairs]
        rep = replay_plans(
            instances[inst_ids],
            paths,
            lengths,
            keys=keys,
            names=names,
            **replay_kwargs,
        )
        returns[src_ids, inst_ids] = rep.returns
        win = label_preferences(returns[:, i0:i1], valid[:, i0:i1], omega)  # [P, n]
        winners[:, i0:i1] = win
        # row index of each candidate plan in the replay batch
        slot = torch.full((S, i1 - i0), -1, dtype=torch.int64)
        slot[cand[:, 0], cand[:, 1]] = torch.arange(cand.shape[0])
        won: dict[int, list[int]] = {}  # replay row of a winning plan -> preferences it wins
        for p, n in (win >= 0).nonzero().tolist():
            won.setdefault(int(slot[win[p, n], n]), []).append(p)
        b_parts, t_parts, p_parts = [], [], []
        for b, prefs in won.items():
            L = int(lengths[b])
            n_distinct += L
            for p in prefs if copies == "each" else [prefs[(len(prefs) - 1) // 2]]:
                b_parts.append(torch.full((L,), b))
                t_parts.append(torch.arange(L))
                p_parts.append(torch.full((L,), p))
        if not b_parts:
            continue
        b_idx, t_idx, p_idx = torch.cat(b_parts), torch.cat(t_parts), torch.cat(p_parts)
        rows = rep.transitions[b_idx, t_idx]
        n = rows.shape[0]
        for key in pref_keys:
            rows.set(key, omega[p_idx].to(torch.float32))
        if not pref_keys:
            rows.set(PREFERENCE_KEY, omega[p_idx].to(torch.float32))
        rows.set(DEMO_KEY, torch.ones(n, 1, dtype=torch.bool))
        writer.write(rows)
        n_shards += 1
        n_rows += n
        log.info("instances %d-%d: %d demonstration rows", i0, i1 - 1, n)
    return returns, winners, n_rows, n_distinct, n_shards


def _pad(paths: torch.Tensor, T1: int) -> torch.Tensor:
    """``[M, T+1, 2]`` cut or padded (last cell repeated) to ``T1`` steps."""
    if paths.shape[1] >= T1:
        return paths[:, :T1]
    return torch.cat([paths, paths[:, -1:].expand(-1, T1 - paths.shape[1], -1)], 1)


def _wins(sources: list[DemoSource], winners: torch.Tensor, omega: torch.Tensor) -> dict:
    """``{lam: {source label: instances won, "none": instances without a candidate}}``."""
    wins = {}
    for p in range(omega.shape[0]):
        row = {src.label: int((winners[p] == s).sum()) for s, src in enumerate(sources)}
        row["none"] = int((winners[p] < 0).sum())
        wins[f"{float(omega[p, 0]):g}"] = row
    return wins


def _source_info(sources, success, too_long, valid, returns, winners) -> list[dict]:
    out = []
    for s, src in enumerate(sources):
        ok = valid[s]
        out.append(
            {
                "label": src.label,
                "solver": src.solver,
                "options": src.options,
                "solutions": src.path,
                "statuses": src.statuses,
                "success": int(success[s].sum()),
                "too_long": int(too_long[s].sum()),
                "candidates": int(ok.sum()),
                "mean_return": returns[s][ok].mean(0).tolist() if ok.any() else None,
                "preferences_won": int((winners == s).sum()),
            }
        )
    return out
