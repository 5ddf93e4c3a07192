"""The MFC-EQ Q-network: shapes, invariances, bad input."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from maif.metrics import best_offset
from maif.modules import (
    MFQNetwork,
    RelativePositionEncoder,
    make_mfq_value_network,
)


def inputs(B: int, M: int):
    obs = torch.randint(0, 2, (B, M, 6, 9, 9), dtype=torch.uint8)
    rel = torch.randint(-7, 8, (B, M, M, 4)).float()
    rel = torch.where(torch.eye(M, dtype=torch.bool)[None, :, :, None], 0.0, rel)
    ma = torch.rand(B, M, 5)
    lam = torch.rand(B)
    return obs, rel, ma / ma.sum(-1, keepdim=True), torch.stack([lam, 1 - lam], -1)


@pytest.fixture(scope="module")
def net():
    torch.manual_seed(0)
    return MFQNetwork().eval()


@pytest.mark.parametrize("B,M", [(1, 1), (2, 3), (3, 16)])
def test_shapes_any_number_of_agents(net, B, M):
    q = net(*inputs(B, M))
    assert q.shape == (B, M, 5, 2)
    assert q.dtype == torch.float32


def test_value_network_keys():
    value_net = make_mfq_value_network()
    obs, rel, ma, pref = inputs(2, 4)
    td = TensorDict(
        {
            "preference": pref,
            "agents": TensorDict(
                {"observation": obs, "relative_position": rel, "mean_action": ma}, [2, 4]
            ),
        },
        [2],
    )
    out = value_net(td)
    assert out["agents", "action_value"].shape == (2, 4, 5, 2)
    assert set(value_net.in_keys) == {
        ("agents", "observation"),
        ("agents", "relative_position"),
        ("agents", "mean_action"),
        "preference",
    }


def test_invariant_to_permuting_other_agents(net):
    obs, rel, ma, pref = inputs(2, 6)
    q = net(obs, rel, ma, pref)
    perm = torch.randperm(6)
    q_perm = net(obs, rel[:, :, perm], ma, pref)  # reorder the message entries m
    torch.testing.assert_close(q, q_perm, atol=1e-5, rtol=1e-5)


def test_equivariant_to_relabelling_agents(net):
    obs, rel, ma, pref = inputs(2, 5)
    q = net(obs, rel, ma, pref)
    perm = torch.randperm(5)
    q_perm = net(obs[:, perm], rel[:, perm][:, :, perm], ma[:, perm], pref)
    torch.testing.assert_close(q[:, perm], q_perm, atol=1e-5, rtol=1e-5)


def test_decentralised_and_independent_of_team_size(net):
    """Agent i's Q from its own inputs alone equals its Q inside the team of M."""
    obs, rel, ma, pref = inputs(2, 7)
    q = net(obs, rel, ma, pref)
    for i in (0, 3, 6):
        qi = net(obs[:, i : i + 1], rel[:, i : i + 1], ma[:, i : i + 1], pref)
        torch.testing.assert_close(q[:, i : i + 1], qi, atol=1e-5, rtol=1e-5)


def test_raster_is_mean_over_others_and_delta_is_best_offset():
    enc = RelativePositionEncoder(radius=3)
    _, rel, _, _ = inputs(2, 4)
    img = enc.rasterise(rel)  # [2, 4, 3, 7, 7]
    torch.testing.assert_close(img.sum((-1, -2)), torch.ones(2, 4, 3))
    # 2 x the team (every other agent duplicated) gives the same fractions
    rel2 = torch.cat([rel, rel], -2)
    torch.testing.assert_close(enc.rasterise(rel2), img)
    delta = best_offset(rel[..., :2], rel[..., 2:])
    assert delta.shape == (2, 4, 2)


def test_bad_input_raises(net):
    obs, rel, ma, pref = inputs(2, 3)
    with pytest.raises(ValueError, match="observation"):
        net(obs[..., :8], rel, ma, pref)
    with pytest.raises(ValueError, match="relative_position"):
        net(obs, rel[..., :3], ma, pref)
    with pytest.raises(ValueError, match="mean_action"):
        net(obs, rel, ma[..., :4], pref)
    with pytest.raises(ValueError, match="sum to 1"):
        net(obs, rel, ma, torch.tensor([[0.5, 0.6], [0.5, 0.5]]))
    with pytest.raises(ValueError, match="disagree"):
        net(obs, rel[:, :2], ma, pref)


def test_gradients_flow_to_every_parameter(net):
    net = MFQNetwork()
    net(*inputs(2, 3)).sum().backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in net.parameters())
