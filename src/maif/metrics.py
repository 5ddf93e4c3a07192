"""Pure tensor metrics of MAiF (DESIGN §1).

Every function is batched over leading dimensions and works on any device.

Formation deviation of positions ``p`` against a desired formation ``g`` (both ``[..., M, 2]``):
``Delta_d = lower_median_i(p_i,d - g_i,d)``, ``F^i = sum_d |(p_i,d - g_i,d) - Delta_d|`` and
``F = sum_i F^i``. It is the least L1 effort to move ``p`` onto a translate of ``g``.

Episode metrics: makespan ``T`` (first step at which every agent is on its current goal with no
switch pending), ``F_avg = (1/M) sum_{t=0..T} F(t)``, ``MIX(lam) = lam*T + (1-lam)*F_avg``.

Example:
    >>> import torch
    >>> from maif.metrics import formation_deviation
    >>> p = torch.tensor([[0, 0], [0, 2]])
    >>> g = torch.tensor([[5, 5], [5, 6]])
    >>> float(formation_deviation(p, g))
    1.0
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

__all__ = [
    "MIX_LAMBDAS",
    "best_offset",
    "formation_deviation",
    "formation_shares",
    "goals_at",
    "episode_metrics",
    "path_metrics",
    "makespan_from_paths",
    "mix",
    "dominates",
    "non_dominated",
    "hypervolume_2d",
    "paired_differences",
    "bootstrap_ci",
]

#: The preferences at which solution sets report ``MIX(lam)`` (DESIGN §2).
MIX_LAMBDAS: tuple[float, ...] = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)


def _check_pair(positions: torch.Tensor, goals: torch.Tensor) -> None:
    if positions.shape[-1] != 2 or goals.shape[-1] != 2:
        raise ValueError(
            f"positions and goals must end in a coordinate dim of size 2, got "
            f"{tuple(positions.shape)} and {tuple(goals.shape)}"
        )
    if positions.shape[-2] != goals.shape[-2]:
        raise ValueError(
            f"positions have {positions.shape[-2]} agents but goals have {goals.shape[-2]}"
        )
    if positions.shape[-2] == 0:
        raise ValueError("formation deviation needs at least one agent")


def best_offset(positions: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
    """Best-fit translation ``Delta`` of the desired formation, ``[..., 2]``.

    The lower median over agents of ``p - g`` per coordinate (``torch.median`` semantics).

    Args:
        positions: ``[..., M, 2]`` current positions.
        goals: ``[..., M, 2]`` desired formation (broadcastable to ``positions``).
    """
    _check_pair(positions, goals)
    diff = positions - goals
    return diff.median(dim=-2).values


def formation_shares(positions: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
    """Per-agent shares ``F^i`` of the formation deviation, ``[..., M]`` float32.

    Args:
        positions: ``[..., M, 2]`` current positions (int or float).
        goals: ``[..., M, 2]`` desired formation.

    Example:
        >>> import torch
        >>> formation_shares(torch.tensor([[0, 0], [0, 3], [1, 0]]),
        ...                  torch.tensor([[0, 0], [0, 1], [1, 0]])).tolist()
        [0.0, 2.0, 0.0]
    """
    _check_pair(positions, goals)
    diff = positions - goals
    delta = diff.median(dim=-2, keepdim=True).values
    return (diff - delta).abs().sum(-1).to(torch.float32)


def formation_deviation(positions: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
    """Formation deviation ``F = sum_i F^i``, shape ``[...]`` float32."""
    return formation_shares(positions, goals).sum(-1)


def goals_at(
    t: torch.Tensor | int,
    goals: torch.Tensor,
    goals_switch: torch.Tensor | None = None,
    switch_step: torch.Tensor | int | None = None,
) -> torch.Tensor:
    """The goals in force at time ``t`` (``goals_switch`` from ``t >= switch_step`` on).

    Args:
        t: time steps ``[T]`` (or a scalar).
        goals: ``[M, 2]`` first goals.
        goals_switch: optional ``[M, 2]`` goals after the switch.
        switch_step: the step of the switch (required with ``goals_switch``).

    Returns:
        ``[T, M, 2]`` (or ``[M, 2]`` for a scalar ``t``).
    """
    t = torch.as_tensor(t, device=goals.device)
    if goals_switch is None:
        return goals.expand(*t.shape, *goals.shape)
    if switch_step is None:
        raise ValueError("goals_switch given without switch_step")
    after = (t >= torch.as_tensor(switch_step, device=goals.device)).reshape(*t.shape, 1, 1)
    return torch.where(after, goals_switch, goals)


def makespan_from_paths(
    paths: torch.Tensor,
    goals: torch.Tensor,
    goals_switch: torch.Tensor | None = None,
    switch_step: int | None = None,
) -> int | None:
    """First time step at which every agent stands on its current goal, or ``None``.

    With a dynamic formation the makespan is never before ``switch_step``.

    Args:
        paths: ``[M, T+1, 2]`` joint paths (positions at ``t = 0..T``).
        goals: ``[M, 2]``.
        goals_switch: optional ``[M, 2]``.
        switch_step: step of the switch.
    """
    t = torch.arange(paths.shape[1], device=paths.device)
    g = goals_at(t, goals, goals_switch, switch_step)  # [T+1, M, 2]
    at_goal = (paths.transpose(0, 1) == g).all(-1).all(-1)  # [T+1]
    if goals_switch is not None:
        at_goal &= t >= switch_step
    hits = at_goal.nonzero()
    return int(hits[0]) if len(hits) else None


def mix(makespan: torch.Tensor | float, f_avg: torch.Tensor | float, lam: float) -> torch.Tensor:
    """``MIX(lam) = lam * T + (1 - lam) * F_avg``."""
    if not 0.0 <= lam <= 1.0:
        raise ValueError(f"MIX preference lam must lie in [0, 1], got {lam}")
    return lam * torch.as_tensor(makespan, dtype=torch.float64) + (1 - lam) * torch.as_tensor(
        f_avg, dtype=torch.float64
    )


def episode_metrics(
    deviation: torch.Tensor,
    num_agents: int,
    makespan: int | None,
    lambdas: Sequence[float] = MIX_LAMBDAS,
) -> dict[str, float]:
    """Metrics of one episode from its deviation trace ``F(0..T')``.

    Args:
        deviation: ``[T'+1]`` formation deviation at ``t = 0..T'``.
        num_agents: ``M``.
        makespan: first step at which the episode terminated, ``None`` on failure.
        lambdas: preferences for the ``MIX`` entries.

    Returns:
        ``{"success", "makespan", "F_avg", "MIX(0.1)", ...}``. On failure the makespan is the
        length of the trace and the F_avg is taken over it; tables average successes only.
    """
    success = makespan is not None
    T = makespan if success else deviation.shape[0] - 1
    if T >= deviation.shape[0]:
        raise ValueError(f"makespan {T} beyond the deviation trace of {deviation.shape[0]} steps")
    f_avg = float(deviation[: T + 1].double().sum()) / num_agents
    out: dict[str, float] = {"success": float(success), "makespan": float(T), "F_avg": f_avg}
    for lam in lambdas:
        out[f"MIX({lam:g})"] = float(mix(T, f_avg, lam))
    return out


def path_metrics(
    paths: torch.Tensor,
    goals: torch.Tensor,
    goals_switch: torch.Tensor | None = None,
    switch_step: int | None = None,
    lambdas: Sequence[float] = MIX_LAMBDAS,
) -> dict[str, float]:
    """``episode_metrics`` of joint paths ``[M, T+1, 2]`` (the desired formation is the goals).

    Example:
        >>> import torch
        >>> paths = torch.tensor([[[0, 0], [0, 1]], [[1, 0], [1, 1]]])
        >>> m = path_metrics(paths, goals=torch.tensor([[0, 1], [1, 1]]))
        >>> m["success"], m["makespan"], m["F_avg"]
        (1.0, 1.0, 0.0)
    """
    T1 = paths.shape[1]
    t = torch.arange(T1, device=paths.device)
    g = goals_at(t, goals, goals_switch, switch_step)
    dev = formation_deviation(paths.transpose(0, 1), g)
    makespan = makespan_from_paths(paths, goals, goals_switch, switch_step)
    return episode_metrics(dev, paths.shape[0], makespan, lambdas)


def dominates(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Whether ``a`` Pareto-dominates ``b`` under minimisation (``[..., K]`` -> ``[...]``)."""
    return (a <= b).all(-1) & (a < b).any(-1)


def non_dominated(points: torch.Tensor) -> torch.Tensor:
    """Mask ``[N]`` of the points ``[N, K]`` that no other point dominates (minimisation).

    Duplicates of a non-dominated point are all kept.

    Example:
        >>> import torch
        >>> non_dominated(torch.tensor([[1., 3.], [2., 2.], [3., 3.]])).tolist()
        [True, True, False]
    """
    if points.ndim != 2:
        raise ValueError(f"points must be [N, K], got {tuple(points.shape)}")
    dom = dominates(points[:, None, :], points[None, :, :])  # [i, j]: i dominates j
    return ~dom.any(0)


def hypervolume_2d(points: torch.Tensor, reference: Sequence[float] | torch.Tensor) -> float:
    """Area dominated by ``points [N, 2]`` and bounded by ``reference`` (minimisation).

    Points that do not strictly improve on the reference in both objectives add nothing.

    Example:
        >>> import torch
        >>> hypervolume_2d(torch.tensor([[1., 2.], [2., 1.]]), reference=[3., 3.])
        3.0
    """
    points = torch.as_tensor(points, dtype=torch.float64)
    ref = torch.as_tensor(reference, dtype=torch.float64)
    if points.ndim != 2 or points.shape[-1] != 2 or ref.shape != (2,):
        raise ValueError(
            f"hypervolume_2d needs points [N, 2] and a reference [2], got "
            f"{tuple(points.shape)} and {tuple(ref.shape)}"
        )
    pts = points[(points < ref).all(-1)]
    if len(pts) == 0:
        return 0.0
    pts = pts[non_dominated(pts)]
    order = torch.argsort(pts[:, 0])
    pts = pts[order]
    area = 0.0
    prev_y = float(ref[1])
    for x, y in pts.tolist():
        if y < prev_y:
            area += (float(ref[0]) - x) * (prev_y - y)
            prev_y = y
    return area


def paired_differences(
    solved: Sequence[bool],
    values: Sequence[float],
    ref_solved: Sequence[bool],
    ref_values: Sequence[float],
) -> list[float]:
    """``values - ref_values`` per instance, over the instances that both runs solved.

    The paired comparison of two solvers on one instance set: each one's mean over its own
    successes averages over different instances when their success rates differ; this does
    not. Give it to :func:`bootstrap_ci` for the mean difference and its interval.

    Raises:
        ValueError: sequences of different lengths (not the same instances).

    Example:
        >>> paired_differences([1, 1, 0], [30.0, 34.0, float("nan")], [1, 1, 1], [32.0, 33.0, 35.0])
        [-2.0, 1.0]
    """
    n = {len(solved), len(values), len(ref_solved), len(ref_values)}
    if len(n) != 1:
        raise ValueError(
            f"paired differences need one value per instance of the same set, got lengths "
            f"{len(solved)}, {len(values)}, {len(ref_solved)}, {len(ref_values)}"
        )
    return [
        float(v) - float(r)
        for s, v, rs, r in zip(solved, values, ref_solved, ref_values, strict=True)
        if s and rs
    ]


def bootstrap_ci(
    values: Sequence[float] | torch.Tensor,
    *,
    confidence: float = 0.95,
    num_resamples: int = 10_000,
    seed: int = 0,
) -> tuple[float, float, float] | None:
    """Mean of ``values`` and its percentile-bootstrap confidence interval ``(mean, lo, hi)``.

    ``num_resamples`` resamples of ``len(values)`` draws with replacement (one seeded torch
    generator, so the interval is reproducible), then the ``(1 - confidence) / 2`` and
    ``(1 + confidence) / 2`` quantiles of the resampled means (Efron & Tibshirani 1993, ch. 13).
    Tables use it for a success rate (values 0/1) and for means over the successful instances
    (a conditional mean: resample the successful rows). ``None`` for no values. NaN values are
    an error (drop failures first, and say so), not silently skipped.

    Example:
        >>> mean, lo, hi = bootstrap_ci([1.0, 1.0, 1.0, 0.0] * 5)
        >>> mean, round(lo, 2), round(hi, 2)
        (0.75, 0.55, 0.9)
        >>> bootstrap_ci([4.0])
        (4.0, 4.0, 4.0)
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    if num_resamples < 1:
        raise ValueError(f"num_resamples must be >= 1, got {num_resamples}")
    v = torch.as_tensor(values, dtype=torch.float64).flatten()
    if v.numel() == 0:
        return None
    if torch.isnan(v).any():
        raise ValueError(
            f"bootstrap_ci got NaN at positions {torch.isnan(v).nonzero().flatten().tolist()[:5]}"
        )
    gen = torch.Generator().manual_seed(seed)
    idx = torch.randint(v.numel(), (num_resamples, v.numel()), generator=gen)
    means = v[idx].mean(1)
    q = torch.tensor([(1 - confidence) / 2, (1 + confidence) / 2], dtype=torch.float64)
    lo, hi = torch.quantile(means, q).tolist()
    return float(v.mean()), lo, hi
