"""Mixed precision (set_precision) and the multi-preference head (forward_preferences)."""

from __future__ import annotations

import copy
import importlib.util
import sys
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

from maif.modules import (
    MFQNetwork,
    MLPStateEncoder,
    PreferenceConditionedHead,
    get_precision,
    has_bf16_units,
    make_mfq_value_network,
    resolve_precision,
    set_precision,
)
from maif.objectives import EnvelopeMeanFieldLoss
from maif.trainers import builders
from maif.trainers.config import ModelConfig, TrainConfig
from tests.modules.test_mfq_network import inputs  # the shared random network inputs

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "precision_agreement.py"


def transitions(B: int, M: int) -> TensorDict:
    def agents():
        obs, rel, ma, _ = inputs(B, M)
        return TensorDict({"observation": obs, "relative_position": rel, "mean_action": ma}, [B, M])

    lam = torch.rand(B)
    f = torch.zeros(B, 1, dtype=torch.bool)
    td = TensorDict({"preference": torch.stack([lam, 1 - lam], -1), "agents": agents()}, [B])
    td["agents", "action"] = torch.nn.functional.one_hot(torch.randint(5, (B, M)), 5)
    td["next"] = TensorDict({"agents": agents(), "done": f, "terminated": f}, [B])
    td["next", "agents", "reward"] = torch.randn(B, M, 2)
    return td


def test_bf16_close_to_fp32_and_everything_float32():
    torch.manual_seed(0)
    net = MFQNetwork()
    x = inputs(4, 6)
    q32 = net(*x)
    set_precision(net, "bf16")
    assert get_precision(net) == "bf16"
    q16 = net(*x)
    assert q16.dtype == torch.float32
    assert all(p.dtype == torch.float32 for p in net.parameters())
    assert not torch.equal(q16, q32)  # bf16 really ran
    scale = q32.abs().max()
    assert (q16 - q32).abs().max() < 0.02 * scale
    q16.sum().backward()
    assert all(p.grad is not None and p.grad.dtype == torch.float32 for p in net.parameters())
    set_precision(net, "fp32")
    assert torch.equal(net(*x), q32)


def test_mlp_encoder_and_value_network_precision():
    enc = MLPStateEncoder(10)
    vn = make_mfq_value_network(
        MFQNetwork(enc, PreferenceConditionedHead(64)), encoder_in_keys=[("agents", "observation")]
    )
    set_precision(vn, "bf16")
    assert enc.compute_dtype == torch.bfloat16
    assert enc(torch.ones(2, 10)).dtype == torch.float32


def test_bad_precision_raises():
    with pytest.raises(ValueError, match="precision must be one of"):
        set_precision(MFQNetwork(), "fp16x")
    with pytest.raises(ValueError, match="no stage"):
        set_precision(torch.nn.Linear(2, 2), "bf16")
    with pytest.raises(ValueError, match="precision must be one of"):
        builders.make_value_network(ModelConfig(), precision="half")


@pytest.mark.parametrize(
    "amx, avx512_bf16, expected",
    [
        (True, False, "bf16"),
        (False, True, "bf16"),
        (False, False, "fp32"),
    ],
)
def test_auto_precision_follows_the_cpu_bf16_units(monkeypatch, amx, avx512_bf16, expected):
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: amx)
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: avx512_bf16)
    assert has_bf16_units("cpu") is (amx or avx512_bf16)
    assert resolve_precision("auto", "cpu") == expected
    assert resolve_precision("fp32", "cpu") == "fp32"  # an explicit choice is kept
    assert resolve_precision("bf16", "cpu") == "bf16"
    net = builders.make_value_network(ModelConfig(), precision="auto")
    assert get_precision(net) == expected
    assert get_precision(set_precision(MFQNetwork(), "auto")) == expected
    assert not has_bf16_units("meta")
    with pytest.raises(ValueError, match=r"precision must be one of .*'auto'.*'half'"):
        resolve_precision("half")


def test_config_default_is_fp32_and_builder_applies_bf16():
    assert TrainConfig().precision == "fp32"
    assert get_precision(builders.make_value_network(ModelConfig(), precision="bf16")) == "bf16"
    assert get_precision(builders.make_value_network(ModelConfig())) == "fp32"


def test_forward_preferences_equals_forward_per_preference():
    torch.manual_seed(0)
    head = PreferenceConditionedHead(16)
    s, ma = torch.randn(3, 4, 16), torch.rand(3, 4, 5)
    lam = torch.rand(3, 6)
    prefs = torch.stack([lam, 1 - lam], -1)  # [3, 6, 2]
    q = head.forward_preferences(s, ma, prefs)
    assert q.shape == (3, 6, 4, 5, 2)
    for p in range(6):
        torch.testing.assert_close(q[:, p], head(s, ma, prefs[:, p]), atol=1e-6, rtol=1e-5)
    # the split first layer equals the layer on the concatenated input
    x = torch.cat([s, ma, prefs[:, :1].expand(3, 4, 2)], -1)
    ref = head.net(x).reshape(3, 4, 5, 2)
    torch.testing.assert_close(head(s, ma, prefs[:, 0]), ref, atol=1e-6, rtol=1e-5)
    with pytest.raises(ValueError, match="preferences must be"):
        head.forward_preferences(s, ma, prefs[:2])


class _NoFastPath(PreferenceConditionedHead):
    forward_preferences = None


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_loss_fast_path_equals_the_expanded_path(precision):
    torch.manual_seed(0)
    net = MFQNetwork()
    slow_net = copy.deepcopy(net)
    slow_head = _NoFastPath(128)
    slow_head.load_state_dict(net.head.state_dict())
    slow_net.head = slow_head
    losses = []
    for n in (net, slow_net):
        set_precision(n, precision)
        loss = EnvelopeMeanFieldLoss(make_mfq_value_network(n), num_preferences=3)
        loss.make_value_estimator(gamma=0.9)
        losses.append(loss)
    fast, slow = losses
    assert fast._multi_preference_head(fast._split_network()[1]) is not None
    assert slow._multi_preference_head(slow._split_network()[1]) is None
    data = transitions(5, 3)
    torch.manual_seed(1)
    out_f = fast(data.clone())
    torch.manual_seed(1)
    out_s = slow(data.clone())
    tol = 1e-5 if precision == "fp32" else 2e-2
    for key in ("loss_a", "loss_b", "l_a"):
        torch.testing.assert_close(out_f[key], out_s[key], atol=tol, rtol=tol)


def test_bf16_loss_close_to_fp32_and_grads_float32():
    torch.manual_seed(0)
    net = MFQNetwork()
    data = transitions(6, 4)
    outs = {}
    for precision in ("fp32", "bf16"):
        set_precision(net, precision)
        loss = EnvelopeMeanFieldLoss(make_mfq_value_network(net), num_preferences=2)
        loss.make_value_estimator(gamma=0.9)
        torch.manual_seed(3)
        out = loss(data.clone())
        (out["loss_a"] + out["loss_b"]).backward()
        grads = [p.grad for p in loss.value_network_params.values(True, True)]
        assert all(g is not None and g.dtype == torch.float32 for g in grads)
        outs[precision] = float(out["loss_a"].detach())
    assert outs["bf16"] == pytest.approx(outs["fp32"], rel=0.05)


def _load_benchmark():
    spec = importlib.util.spec_from_file_location("precision_agreement", BENCH)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow
def test_shipped_model_greedy_actions_agree_in_bf16():
    """8 instances of 32x32 / 10 (the benchmark's full figure uses 64): >= 99 % agent-steps."""
    from maif.envs import InstanceGenerator
    from maif.solvers.learned import PACKAGED_CHECKPOINT, load_policy_network

    bench = _load_benchmark()
    net, fov = load_policy_network(PACKAGED_CHECKPOINT)
    insts = InstanceGenerator(32, 9, 10, seed=0).sample(8)
    res = bench.agreement(net, insts, fov=fov, max_steps=128)
    assert res["agent_steps"] > 1000
    assert res["agreement"] >= 0.99
    assert res["max_abs_q_diff"] > 0  # bf16 really ran
    assert get_precision(net) == "fp32"  # the caller's network is untouched
