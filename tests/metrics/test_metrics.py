"""maif.metrics: deviation, episode metrics, Pareto tools."""

from __future__ import annotations

import itertools

import pytest
import torch

from maif.metrics import (
    best_offset,
    dominates,
    episode_metrics,
    formation_deviation,
    formation_shares,
    goals_at,
    hypervolume_2d,
    makespan_from_paths,
    mix,
    non_dominated,
    path_metrics,
)


def test_swarm_paper_figure_one():
    # SWARM-MAPF.md: Fig. 1 has F(0) = 5 with Delta* = (3, -1); rebuild an equivalent case
    g = torch.tensor([[0, 0], [0, 1], [0, 2]])
    p = g + torch.tensor([3, -1]) + torch.tensor([[0, 0], [2, 0], [0, 3]])
    assert best_offset(p, g).tolist() == [3, -1]
    assert float(formation_deviation(p, g)) == 5.0


def test_shares_from_relative_positions_agree():
    torch.manual_seed(0)
    p = torch.randint(0, 20, (6, 2))
    g = torch.randint(0, 20, (6, 2))
    # agent i: Delta*_i = median_m (p^{i,m} - g^{i,m}), F^i = |Delta*_i|_1 (DESIGN §1)
    rel = (p[None] - p[:, None]) - (g[None] - g[:, None])  # [i, m, 2]
    local = rel.median(dim=1).values.abs().sum(-1).float()
    assert torch.equal(local, formation_shares(p, g))


def test_batched_shapes_and_errors():
    p = torch.zeros(4, 3, 5, 2, dtype=torch.long)
    assert formation_deviation(p, p).shape == (4, 3)
    assert formation_shares(p, p).shape == (4, 3, 5)
    with pytest.raises(ValueError, match="agents"):
        formation_deviation(torch.zeros(3, 2), torch.zeros(4, 2))
    with pytest.raises(ValueError, match="size 2"):
        formation_deviation(torch.zeros(3, 3), torch.zeros(3, 3))


def test_path_metrics_hand_checked():
    goals = torch.tensor([[0, 2], [1, 2]])
    paths = torch.tensor(
        [
            [[0, 0], [0, 1], [0, 2], [0, 2]],
            [[1, 0], [1, 0], [1, 1], [1, 2]],
        ]
    )
    m = path_metrics(paths, goals)
    # F(t): 0, 1, 1, 0 -> F_avg = 2 / 2 agents
    assert m["success"] == 1.0 and m["makespan"] == 3.0 and m["F_avg"] == 1.0
    assert m["MIX(0.5)"] == pytest.approx(2.0)
    assert m["MIX(0.1)"] == pytest.approx(0.1 * 3 + 0.9 * 1)


def test_makespan_with_dynamic_switch():
    goals = torch.tensor([[0, 1]])
    sw = torch.tensor([[0, 0]])
    paths = torch.tensor([[[0, 0], [0, 1], [0, 1], [0, 0]]])
    assert makespan_from_paths(paths, goals) == 1
    assert makespan_from_paths(paths, goals, sw, switch_step=2) == 3
    assert makespan_from_paths(paths[:, :3], goals, sw, switch_step=2) is None
    g = goals_at(torch.arange(4), goals, sw, 2)
    assert g[:, 0].tolist() == [[0, 1], [0, 1], [0, 0], [0, 0]]


def test_failed_episode_metrics():
    m = episode_metrics(torch.tensor([0.0, 2.0, 4.0]), num_agents=2, makespan=None)
    assert m["success"] == 0.0 and m["makespan"] == 2.0 and m["F_avg"] == 3.0


def test_mix_rejects_bad_lambda():
    with pytest.raises(ValueError, match="lam"):
        mix(1.0, 1.0, 1.2)


def test_pareto_tools():
    pts = torch.tensor([[1.0, 5.0], [2.0, 2.0], [3.0, 1.0], [3.0, 3.0], [2.0, 2.0]])
    assert non_dominated(pts).tolist() == [True, True, True, False, True]
    assert bool(dominates(pts[1], pts[3])) and not bool(dominates(pts[1], pts[4]))
    # brute force hypervolume on a unit lattice
    ref = (4.0, 6.0)
    hv = hypervolume_2d(pts, ref)
    cells = sum(
        1
        for x, y in itertools.product(range(4), range(6))
        if any(px <= x and py <= y for px, py in pts.tolist())
    )
    assert hv == cells
    assert hypervolume_2d(torch.tensor([[5.0, 7.0]]), ref) == 0.0


def test_bootstrap_ci_covers_the_mean_is_seeded_and_rejects_nan():
    from maif.metrics import bootstrap_ci

    values = torch.arange(20, dtype=torch.float64)
    mean, lo, hi = bootstrap_ci(values)
    assert mean == 9.5 and 6.0 < lo < 9.5 < hi < 13.0
    assert bootstrap_ci(values) == (mean, lo, hi)  # seeded
    assert bootstrap_ci(values, seed=1) != (mean, lo, hi)
    narrow = bootstrap_ci(values, confidence=0.5)
    assert lo < narrow[1] < narrow[2] < hi
    assert bootstrap_ci([]) is None
    with pytest.raises(ValueError, match="NaN"):
        bootstrap_ci([1.0, float("nan")])
    with pytest.raises(ValueError, match="confidence"):
        bootstrap_ci(values, confidence=1.0)
