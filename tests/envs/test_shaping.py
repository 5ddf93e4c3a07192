"""``ShortestPathShaping``: ``kappa * (d_t - d_{t+1})`` on the path objective, on string maps."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs import TransformedEnv

from maif.envs import MAiFEnv, ShortestPathShaping, instances_from_maps, parse_actions

MOVE, HIT, KAPPA = -0.075, -0.5, 0.05
TOWARD, AWAY = round(MOVE + KAPPA, 4), round(MOVE - KAPPA, 4)


def step_costs(grid: str, *steps: str, kappa: float = KAPPA) -> list[list[float]]:
    env = TransformedEnv(
        MAiFEnv(instances=instances_from_maps(grid), batch_size=[1]), ShortestPathShaping(kappa)
    )
    td = env.reset()
    out = []
    for moves in steps:
        td.set(("agents", "action"), parse_actions(moves))
        td = env.step(td)
        out.append([round(v, 4) for v in td["next", "agents", "reward"][0, :, 0].tolist()])
        td = td["next"].clone()
    return out


def test_toward_away_wait_and_bump():
    # a's goal is two cells right; b's path to B goes down then left (the wall blocks left)
    grid = """
        a.A.
        .#b.
        .B..
    """
    assert step_costs(grid, "RD") == [[TOWARD, TOWARD]]
    assert step_costs(grid, "LW") == [[HIT, MOVE]]  # a bumps into the border: no progress
    assert step_costs(grid, "DU") == [[AWAY, AWAY]]  # both step off their paths
    assert step_costs(grid, "WL") == [[MOVE, HIT]]  # b bumps into the wall


def test_reaching_the_goals_and_the_formation_objective_untouched():
    grid = """
        A.
        .B
        ab
    """
    assert step_costs(grid, "UU", "UW") == [[TOWARD, TOWARD], [round(3.0 + KAPPA, 4), 3.0]]
    shaped = TransformedEnv(
        MAiFEnv(instances=instances_from_maps(grid), batch_size=[1]), ShortestPathShaping(KAPPA)
    )
    plain = MAiFEnv(instances=instances_from_maps(grid), batch_size=[1])
    rewards = []
    for env in (shaped, plain):
        td = env.reset()
        td.set(("agents", "action"), parse_actions("WU"))
        rewards.append(env.step(td)["next", "agents", "reward"][0])
    torch.testing.assert_close(rewards[0][:, 1], rewards[1][:, 1])  # -F^i is the env's
    assert rewards[1][:, 1].abs().sum() > 0


def test_rejects_negative_kappa():
    with pytest.raises(ValueError, match="kappa"):
        ShortestPathShaping(-0.1)
