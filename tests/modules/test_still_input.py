"""The stall counters as a network input: ``RelativePositionEncoder(still_steps=K)``."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from maif.modules import (
    MFQNetwork,
    MFQStateEncoder,
    ObservationEncoder,
    PreferenceConditionedHead,
    RelativePositionEncoder,
    make_mfq_value_network,
)
from maif.modules.keys import STILL_KEY


def message(B: int = 2, M: int = 3) -> torch.Tensor:
    """A relative-position message ``[B, M, M, 4]`` of M agents on a line (zeros for m = i)."""
    pos = torch.stack([torch.zeros(M), torch.arange(M, dtype=torch.float32)], -1)  # (0, m)
    goal = pos + torch.tensor([1.0, 0.0])
    p = pos[None, :, :] - pos[:, None, :]  # p^{i,m} = p_m - p_i
    g = goal[None, :, :] - goal[:, None, :]
    return torch.cat([p, g], -1).expand(B, M, M, 4).clone()


def test_the_fourth_channel_holds_each_other_agents_saturated_count():
    enc = RelativePositionEncoder(2, still_steps=4)
    rel = message(1, 3)
    still = torch.tensor([[[0], [2], [9]]])  # agent 2 saturates at 4
    stalled = enc._stalled(still, rel.shape)
    assert stalled.tolist() == [[0.0, 0.5, 1.0]]
    img = enc.rasterise(rel[0, 0], stalled[0])  # agent 0 sees 1 at (0, +1), 2 at (0, +2)
    assert img.shape == (4, 5, 5)
    assert img[3, 2, 3].item() == pytest.approx(0.5 * 0.5)  # fraction 1/2 times 2/4
    assert img[3, 2, 4].item() == pytest.approx(0.5 * 1.0)
    assert img[3].sum().item() == pytest.approx(0.75)
    assert torch.equal(img[:3], RelativePositionEncoder(2).rasterise(rel[0, 0]))


def test_an_expanded_encoder_computes_the_same_until_trained():
    torch.manual_seed(0)
    old = MFQStateEncoder(ObservationEncoder(), RelativePositionEncoder())
    new = MFQStateEncoder(
        ObservationEncoder(), RelativePositionEncoder(still_steps=8), out_features=128
    )
    state = RelativePositionEncoder.expanded_state(old.state_dict(), "relative_position_encoder.")
    new.load_state_dict(state)
    obs = torch.randint(0, 2, (2, 3, 6, 9, 9), dtype=torch.uint8)
    rel = message()
    still = torch.randint(0, 20, (2, 3, 1))
    assert torch.allclose(old(obs, rel), new(obs, rel, still), atol=1e-6)
    assert old.state_dict()["relative_position_encoder.conv.0.weight"].shape[1] == 3  # untouched
    with torch.no_grad():  # once the new weights move, the counts matter
        new.relative_position_encoder.conv[0].weight[:, 3] = 1.0
    assert not torch.allclose(new(obs, rel, still), new(obs, rel, torch.zeros_like(still)))


def test_errors_name_the_input():
    enc = RelativePositionEncoder(still_steps=4)
    with pytest.raises(ValueError, match=r"still_steps=4.*\('agents', 'still'\).*StillCounter"):
        enc(message())
    with pytest.raises(ValueError, match="still must be"):
        enc(message(2, 3), torch.zeros(2, 4, 1))
    with pytest.raises(ValueError, match="reads no stall counter"):
        RelativePositionEncoder()(message(), torch.zeros(2, 3, 1))
    with pytest.raises(ValueError, match="still_steps must be an integer >= 0"):
        RelativePositionEncoder(still_steps=-1)
    with pytest.raises(ValueError, match="already reads"):
        enc.expand_still_input(4)


def test_the_value_network_reads_the_key_and_the_loss_stores_it():
    from maif.trainers.builders import make_loss, make_value_network
    from maif.trainers.config import LossConfig, ModelConfig

    enc = MFQStateEncoder(ObservationEncoder(), RelativePositionEncoder(still_steps=4))
    net = make_mfq_value_network(MFQNetwork(enc, PreferenceConditionedHead(enc.out_features)))
    assert STILL_KEY in net.in_keys
    td = TensorDict(
        {
            "preference": torch.tensor([[0.5, 0.5]]),
            "agents": TensorDict(
                {
                    "observation": torch.zeros(1, 3, 6, 9, 9, dtype=torch.uint8),
                    "relative_position": message(1, 3),
                    "mean_action": torch.zeros(1, 3, 5),
                    "still": torch.tensor([[[0], [3], [5]]]),
                },
                [1, 3],
            ),
        },
        [1],
    )
    assert net(td)["agents", "action_value"].shape == (1, 3, 5, 2)
    built = make_value_network(ModelConfig(still_steps=4))
    loss = make_loss(built, LossConfig())
    assert STILL_KEY in loss.in_keys and ("next", STILL_KEY) in loss.in_keys
    assert STILL_KEY not in make_value_network(ModelConfig()).in_keys
