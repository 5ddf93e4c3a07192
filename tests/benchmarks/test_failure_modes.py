"""``benchmarks/failure_modes.py``: the stall report of a rollout's unsolved instances."""

from __future__ import annotations

import pytest
import torch

from benchmarks import failure_modes as fm
from maif.envs.grid import parse_map


def frozen(text: str, steps: int) -> tuple[torch.Tensor, torch.Tensor]:
    """``(paths [1, M, steps+1, 2], goals [1, M, 2])`` of a map whose agents never move."""
    m = parse_map(text)
    starts, goals = m["starts"], m["goals"]
    return starts[None, :, None].expand(1, -1, steps + 1, 2), goals[None]


def test_a_waiting_agent_behind_a_finished_one_is_a_stall():
    # a waits two cells from its goal A; a second agent sits on its own goal between them
    paths, goals = frozen(
        """
        a.A
        ...
        """,
        steps=5,
    )
    goals = goals.clone()
    paths = torch.cat([paths, torch.tensor([0, 1]).expand(1, 1, 6, 2)], 1)
    goals = torch.cat([goals, torch.tensor([[[0, 1]]])], 1)
    (r,) = fm.stall_report(paths, goals, torch.tensor([False]), window=5, near=3)
    assert r == {
        "instance": 0,
        "off_goal": [0],
        "distance": [2],
        "idle_steps": [5],
        "blocked_by_finished": [1],
        "stall": True,
    }


def test_far_or_recently_moving_agents_are_no_stall_and_solved_instances_are_skipped():
    paths, goals = frozen(
        """
        a.....A
        """,
        steps=4,
    )
    paths = paths.clone()
    paths[0, 0, 4] = torch.tensor([0, 1])  # a moved at the last step
    two = torch.cat([paths, paths]), torch.cat([goals, goals])
    records = fm.stall_report(*two, torch.tensor([True, False]), window=2, near=3)
    assert [r["instance"] for r in records] == [1]
    (r,) = records
    assert r["distance"] == [5] and r["idle_steps"] == [0] and r["blocked_by_finished"] == [0]
    assert r["stall"] is False
    line = fm.summarise("set", torch.tensor([True, False]), records)
    assert line == "| set | 2 | 0.50 | 1 | 0 | 1 | 5.0 | 0 |"


def test_bad_shapes_are_named():
    paths, goals = frozen("aA", steps=2)
    with pytest.raises(ValueError, match=r"paths must be \[N, M, T\+1, 2\]"):
        fm.stall_report(paths[0], goals, torch.tensor([False]))
    with pytest.raises(ValueError, match="goals"):
        fm.stall_report(paths, goals[0], torch.tensor([False]))
    with pytest.raises(ValueError, match="window and near"):
        fm.stall_report(paths, goals, torch.tensor([False]), window=0)
