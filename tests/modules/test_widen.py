"""Growing a trained network into wider ``model.*``: ``widen_mfq_network`` and ``init_widen``."""

from __future__ import annotations

import pytest
import torch

from maif.envs import InstanceGenerator
from maif.modules import MFQNetwork, widen_mfq_network
from maif.trainers import MFCEQTrainer, greedy_rollout, load_config
from maif.trainers.builders import make_value_network
from maif.trainers.checkpoint import read_checkpoint
from maif.trainers.config import ModelConfig

WIDE = [
    "model.obs_channels=[12,16]",
    "model.obs_features=96",
    "model.rel_channels=[8,12]",
    "model.rel_features=48",
    "model.state_features=80",
    "model.hidden=72",
]


def _mfq(value_network):
    return MFQNetwork(value_network.module[0].module, value_network.module[1].module)


def _inputs(M=4, still=False):
    g = torch.Generator().manual_seed(0)
    args = [
        torch.randint(0, 2, (3, M, 6, 9, 9), generator=g).to(torch.uint8),
        torch.randint(-6, 7, (3, M, M, 4), generator=g).float(),
    ]
    if still:
        args.append(torch.randint(0, 9, (3, M, 1), generator=g))
    return (*args, torch.rand(3, M, 5, generator=g), torch.tensor([[0.3, 0.7]] * 3))


@pytest.mark.parametrize("still_steps", [0, 4])
def test_the_wider_network_computes_the_same_q_and_its_new_units_train(still_steps):
    small = ModelConfig(
        obs_channels=[8, 16], obs_features=32, rel_channels=[4, 8], rel_features=16,
        state_features=32, hidden=24, still_steps=still_steps,
    )  # fmt: skip
    big = ModelConfig(
        obs_channels=[12, 20], obs_features=48, rel_channels=[4, 16], rel_features=40,
        state_features=64, hidden=56, still_steps=still_steps,
    )  # fmt: skip
    torch.manual_seed(0)
    source, target = make_value_network(small), make_value_network(big)
    before = {k: v.clone() for k, v in source.state_dict().items()}
    widen_mfq_network(_mfq(source), _mfq(target))
    args = _inputs(still=still_steps > 0)
    q_small, q_big = _mfq(source)(*args), _mfq(target)(*args)
    assert torch.allclose(q_small, q_big, atol=1e-5)
    assert all(torch.equal(before[k], v) for k, v in source.state_dict().items())  # untouched
    # the weights from the new units are zero, but their gradients are not: they train
    q_big.sum().backward()
    out = _mfq(target).head.net[4].weight
    assert out[:, 24:].eq(0).all() and out.grad[:, 24:].abs().sum() > 0


def test_widening_refuses_a_narrower_or_differently_shaped_target():
    small = make_value_network(ModelConfig(hidden=32))
    with pytest.raises(ValueError, match="head.net.0: the target is narrower"):
        widen_mfq_network(_mfq(small), _mfq(make_value_network(ModelConfig(hidden=16))))
    with pytest.raises(ValueError, match="model.rel_radius differs"):
        widen_mfq_network(_mfq(small), _mfq(make_value_network(ModelConfig(rel_radius=3))))
    with pytest.raises(TypeError, match="must be an MFQNetwork"):
        widen_mfq_network(torch.nn.Linear(2, 2), _mfq(small))


def smoke(out, *extra):
    return load_config(
        ["experiment=smoke", f"out_dir={out}", "progress=false", "eval.every=0", *extra]
    )


def test_init_widen_starts_a_wider_run_from_a_narrower_checkpoint(tmp_path):
    first = MFCEQTrainer(smoke(tmp_path / "a", "collector.total_frames=256")).train()
    saved = read_checkpoint(first.checkpoint_path)
    grown = MFCEQTrainer(
        smoke(tmp_path / "b", f"init_from={tmp_path / 'a'}", "init_widen=true", *WIDE)
    )
    insts = InstanceGenerator(12, 3, 3, seed=5).sample(4)
    a = greedy_rollout(first.value_network, insts, max_steps=12)
    b = greedy_rollout(grown.value_network, insts, max_steps=12)
    assert torch.equal(a["paths"], b["paths"])
    # online and target both grew, with the same new units (a soft update mixes like with like)
    state = grown.loss.state_dict()
    key = "module.1.module.net.2.weight"
    online, target = (
        state[f"value_network_params.{key}"],
        state[f"target_value_network_params.{key}"],
    )
    assert online.shape == (72, 72) and torch.equal(online[32:], target[32:])
    assert torch.equal(
        read_checkpoint(first.checkpoint_path)["loss"]["zeta"], saved["loss"]["zeta"]
    )
    grown.train()  # it trains at its widths
    # with init_optimizer, Adam's moments of the old weights are kept, the new ones zero
    opt = MFCEQTrainer(
        smoke(tmp_path / "c", f"init_from={tmp_path / 'a'}", "init_widen=true",
              "init_optimizer=true", *WIDE)
    ).optimizer.state_dict()["state"]  # fmt: skip
    head2 = [".".join(k) for k in grown.loss.value_network_params.keys(True, True)].index(key)
    m, m0 = opt[head2]["exp_avg_sq"], saved["optimizer"]["state"][head2]["exp_avg_sq"]
    assert m.shape == (72, 72) and torch.equal(m[:32, :32], m0) and m[32:].eq(0).all()
    with pytest.raises(ValueError, match="init_widen=true need init_from=CKPT"):
        MFCEQTrainer(smoke(tmp_path / "e", "init_widen=true", *WIDE))
    with pytest.raises(ValueError, match="another shape"):  # without the flag: refused
        MFCEQTrainer(smoke(tmp_path / "d", f"init_from={tmp_path / 'a'}", *WIDE))


def test_widened_state_leaves_the_checkpoint_alone_and_checks_the_moments(tmp_path):
    from maif.trainers.checkpoint import with_widened_network

    first = MFCEQTrainer(smoke(tmp_path / "a", "collector.total_frames=256")).train()
    state = read_checkpoint(first.checkpoint_path)
    wide = MFCEQTrainer(smoke(tmp_path / "b", *WIDE))
    names = [".".join(k) for k in wide.loss.value_network_params.keys(True, True)]
    before = {k: v.clone() for k, v in state["policy_network"].items()}
    out = with_widened_network(state, wide.value_network, 9, names)
    assert all(torch.equal(before[k], v) for k, v in state["policy_network"].items())
    assert out["policy_network"]["module.1.module.net.2.weight"].shape == (72, 72)
    no_moments = dict(state, optimizer={**state["optimizer"], "state": {}})
    assert (
        with_widened_network(no_moments, wide.value_network, 9, names)["optimizer"]["state"] == {}
    )
    partial = {0: state["optimizer"]["state"][0]}
    with pytest.raises(ValueError, match="optimizer has moments for parameters"):
        with_widened_network(dict(state, optimizer={**state["optimizer"], "state": partial}),
                             wide.value_network, 9, names)  # fmt: skip
    with pytest.raises(ValueError, match="init_widen needs a maif train checkpoint"):
        with_widened_network({"loss": {}}, wide.value_network, 9)
