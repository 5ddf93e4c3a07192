"""EnvelopeMeanFieldLoss, in the style of torchrl's loss tests."""

from __future__ import annotations

import itertools

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictPrioritizedReplayBuffer
from torchrl.objectives import HardUpdate, SoftUpdate

from maif.modules import MFQNetwork, make_mfq_value_network
from maif.objectives import (
    EnvelopeMeanFieldLoss,
    HomotopySchedule,
    TeamMean,
    TeamSum,
)
from tests.objectives.mock_batch import make_transitions

pytestmark = pytest.mark.filterwarnings("ignore:No target network updater")


def make_loss(num_actions: int = 5, **kwargs) -> EnvelopeMeanFieldLoss:
    net = make_mfq_value_network(MFQNetwork(num_actions=num_actions))
    loss = EnvelopeMeanFieldLoss(net, **kwargs)
    loss.make_value_estimator(gamma=0.9)
    return loss


class FixedSampler:
    """A deterministic Omega: the same preferences for every transition."""

    def __init__(self, prefs: torch.Tensor) -> None:
        self.prefs = prefs

    def __call__(self, shape, device):
        return self.prefs.expand(*shape, self.prefs.shape[-1]).clone()


# ----------------------------------------------------------------------------- keys


def test_set_keys_round_trip_and_unknown_key():
    loss = make_loss()
    default = loss.tensor_keys.reward
    loss.set_keys(reward=("agents", "vec_reward"), priority="prio")
    assert loss.tensor_keys.reward == ("agents", "vec_reward")
    assert ("next", ("agents", "vec_reward")) in loss.in_keys
    loss.set_keys(reward=None)
    assert loss.tensor_keys.reward == default
    with pytest.raises(ValueError, match="not an accepted tensordict key"):
        loss.set_keys(not_a_key="x")


def test_nested_keys():
    loss = make_loss(num_preferences=2)
    loss.set_keys(reward=("agents", "team", "reward"), priority=("stats", "td_error"))
    data = make_transitions(4, 3)
    data["next", "agents", "team"] = TensorDict(
        {"reward": data["next", "agents", "reward"]}, [4, 3]
    )
    del data["next", "agents", "reward"]
    out = loss(data)
    assert torch.isfinite(out["loss_a"])
    assert data["stats", "td_error"].shape == (4,)


def test_preference_key_must_be_read_by_network():
    loss = make_loss()
    loss.set_keys(preference="other_preference")
    data = make_transitions(2, 2)
    data["other_preference"] = data["preference"]
    with pytest.raises(ValueError, match="does not read the preference key"):
        loss(data)


# ----------------------------------------------------------------------------- params


def test_gradients_only_on_online_params():
    loss = make_loss(num_preferences=3)
    out = loss(make_transitions(4, 3))
    (out["loss_a"] + out["loss_b"]).backward()
    grads = [p.grad for p in loss.value_network_params.values(True, True)]
    assert all(g is not None for g in grads)
    assert any(g.abs().sum() > 0 for g in grads)
    for p in loss.target_value_network_params.values(True, True):
        assert p.grad is None
    # the loss's parameters are the online ones only
    n_online = sum(p.numel() for p in loss.value_network_params.values(True, True))
    assert sum(p.numel() for p in loss.parameters()) == n_online


@pytest.mark.parametrize("updater_cls", [SoftUpdate, HardUpdate])
def test_target_changes_only_when_updater_steps(updater_cls):
    loss = make_loss(num_preferences=2)
    if updater_cls is SoftUpdate:
        updater = SoftUpdate(loss, tau=0.5)
    else:
        updater = HardUpdate(loss, value_network_update_interval=2)
    optim = torch.optim.SGD(loss.parameters(), lr=0.1)
    target0 = loss.target_value_network_params.clone()
    out = loss(make_transitions(4, 2))
    (out["loss_a"] + out["loss_b"]).backward()
    optim.step()
    assert (loss.target_value_network_params == target0).all()
    online = loss.value_network_params.data
    assert not (online == target0).all()
    updater.step()
    if updater_cls is HardUpdate:
        updater.step()  # torchrl copies on the (interval + 1)-th call
        assert (loss.target_value_network_params == target0).all()  # interval not reached
        updater.step()
        assert (loss.target_value_network_params == online).all()
    else:
        assert not (loss.target_value_network_params == target0).all()


# ----------------------------------------------------------------------------- shapes


@pytest.mark.parametrize("B,M,P", [(1, 1, 1), (3, 4, 2), (2, 7, 5)])
def test_shapes(B, M, P):
    loss = make_loss(num_preferences=P)
    data = make_transitions(B, M)
    terms = loss.compute_td(data)
    assert terms["preferences"].shape == (B, P + 1, 2)
    assert terms["prediction"].shape == (B, P + 1, 2)
    assert terms["target"].shape == (B, P + 1, 2)
    assert terms["choice"].shape == (B, P + 1)
    out = loss(data)
    assert out["loss_a"].shape == () and out["loss_b"].shape == ()
    assert data["td_error"].shape == (B,)


def test_time_batch_and_reduction_none():
    loss = make_loss(num_preferences=2, reduction="none")
    data = make_transitions((2, 3), 2)
    out = loss(data)
    assert out["loss_a"].shape == (2, 3)
    assert data["td_error"].shape == (2, 3)


def test_own_preference_is_first_candidate():
    loss = make_loss(num_preferences=3)
    data = make_transitions(5, 2)
    prefs = loss.compute_td(data)["preferences"]
    torch.testing.assert_close(prefs[:, 0], data["preference"])
    torch.testing.assert_close(prefs.sum(-1), torch.ones(5, 4))
    loss2 = make_loss(num_preferences=3, include_own_preference=False)
    assert loss2.compute_td(data)["preferences"].shape == (5, 3, 2)


# ----------------------------------------------------------------------------- the operator


def _q(net, agents: TensorDict, pref: torch.Tensor) -> torch.Tensor:
    """Q [M, A, K] of one state ``agents [M]`` under one preference ``[K]``."""
    td = TensorDict({"agents": agents.unsqueeze(0).clone(), "preference": pref[None]}, [1])
    return net(td)["agents", "action_value"][0]


@pytest.mark.parametrize(
    "double_q, value_max", [(True, None), (False, None), (True, (None, 0.05)), (False, (0.1, None))]
)
def test_envelope_target_equals_brute_force(double_q, value_max):
    A, M, B, gamma = 3, 2, 3, 0.9
    extra = torch.tensor([[0.1, 0.9], [0.8, 0.2]])
    loss = make_loss(
        num_actions=A,
        num_preferences=2,
        preference_sampler=FixedSampler(extra),
        double_q=double_q,
        value_max=value_max,
    )
    bound = torch.tensor([float("inf") if b is None else b for b in value_max or (None, None)])
    # make the target network differ from the online one
    with torch.no_grad():
        for p in loss.target_value_network_params.values(True, True):
            p.add_(0.3 * torch.randn_like(p))
    term = torch.tensor([[False], [True], [False]])
    trunc = torch.tensor([[False], [False], [True]])
    data = make_transitions(B, M, num_actions=A, terminated=term, truncated=trunc)
    terms = loss.compute_td(data)

    net = loss.value_network
    online, target_p = loss.value_network_params, loss.target_value_network_params
    for n in range(B):
        W = torch.cat([data["preference"][n : n + 1], extra])  # [P, K]
        with online.to_module(net):
            q_now = [_q(net, data["agents"][n], w) for w in W]
            q_sel = [_q(net, data["next", "agents"][n], w) for w in W]
        with target_p.to_module(net):
            q_tgt = [_q(net, data["next", "agents"][n], w) for w in W]
        if not double_q:
            q_sel = q_tgt
        q_sel = [torch.minimum(q, bound) for q in q_sel]
        q_tgt = [torch.minimum(q, bound) for q in q_tgt]
        a = data["agents", "action"][n].argmax(-1)
        r = data["next", "agents", "reward"][n].sum(0)
        for p, w in enumerate(W):
            best, arg = -float("inf"), None
            for q in range(len(W)):
                for joint in itertools.product(range(A), repeat=M):
                    val = sum(float(w @ q_sel[q][j, joint[j]].detach()) for j in range(M))
                    if val > best:
                        best, arg = val, (q, joint)
            q_star, a_star = arg
            boot = sum(q_tgt[q_star][j, a_star[j]] for j in range(M))
            y = r + gamma * (0.0 if term[n] else 1.0) * boot
            pred = sum(q_now[p][j, a[j]] for j in range(M))
            torch.testing.assert_close(terms["target"][n, p], y.detach(), atol=1e-4, rtol=1e-4)
            torch.testing.assert_close(terms["prediction"][n, p], pred, atol=1e-4, rtol=1e-4)
            assert int(terms["choice"][n, p]) == q_star


def test_value_max_clips_the_bootstrap_of_a_drifted_value():
    data = make_transitions(4, 3)
    loss = make_loss(num_preferences=2)
    params = loss.target_value_network_params
    out_bias = [k for k in params.keys(True, True) if k[-1] == "bias"][-1]  # [A * K]
    with torch.no_grad():  # every target Q2 far above any return: -F^i is never positive
        params[out_bias].view(-1, 2)[:, 1] += 100.0
    free = loss.compute_td(data)["target"]
    loss_b = make_loss(num_preferences=2, value_max=(None, 0.0))
    loss_b.load_state_dict(loss.state_dict())
    bounded = loss_b.compute_td(data)["target"]
    team_r = data["next", "agents", "reward"].sum(-2).unsqueeze(1)
    assert (free[..., 1] > team_r[..., 1] + 100).all()  # bootstraps the drifted values
    torch.testing.assert_close(bounded[..., 1], team_r[..., 1].expand(4, 3))  # r + gamma * 0
    with pytest.raises(ValueError, match="value_max"):
        make_loss(value_max=())
    with pytest.raises(ValueError, match="3 bounds"):
        make_loss(value_max=(None, 0.0, 1.0)).compute_td(data)


def test_terminated_has_no_bootstrap_truncated_has():
    term = torch.tensor([[True], [False]])
    trunc = torch.tensor([[False], [True]])
    loss = make_loss(num_preferences=2)
    data = make_transitions(2, 3, terminated=term, truncated=trunc)
    target = loss.compute_td(data)["target"]
    team_r = data["next", "agents", "reward"].sum(-2)
    torch.testing.assert_close(target[0], team_r[0].expand(3, 2))
    assert not torch.allclose(target[1], team_r[1].expand(3, 2))


def test_gamma_is_carried_by_value_estimator():
    loss = make_loss(num_preferences=1)
    data = make_transitions(3, 2)
    loss.make_value_estimator(gamma=0.0)
    assert loss.gamma == 0.0
    target = loss.compute_td(data)["target"]
    torch.testing.assert_close(
        target, data["next", "agents", "reward"].sum(-2).unsqueeze(1).expand(3, 2, 2)
    )
    loss.make_value_estimator(gamma=0.5)
    assert loss.gamma == 0.5


def test_team_reduction_is_pluggable():
    data = make_transitions(3, 4)
    torch.manual_seed(1)
    t_sum = make_loss(num_preferences=0, team_reduction=TeamSum())
    t_mean = EnvelopeMeanFieldLoss(
        t_sum.value_network, num_preferences=0, team_reduction=TeamMean()
    )
    t_mean.make_value_estimator(gamma=0.9)
    s, m = t_sum.compute_td(data), t_mean.compute_td(data)
    torch.testing.assert_close(s["prediction"], 4 * m["prediction"])


# ----------------------------------------------------------------------------- homotopy


def _grads(loss, value):
    loss.zero_grad()
    value.backward()
    return torch.cat([p.grad.flatten() for p in loss.value_network_params.values(True, True)])


def test_homotopy_endpoints():
    data = make_transitions(4, 3)
    sampler = FixedSampler(torch.tensor([[0.3, 0.7], [0.6, 0.4]]))
    loss = make_loss(num_preferences=2, preference_sampler=sampler)

    loss.zeta = 0.0
    out = loss(data.clone())
    assert float(out["loss_b"]) == 0.0
    torch.testing.assert_close(out["loss_a"].detach(), out["l_a"])
    terms = loss.compute_td(data.clone())
    l_a = (terms["target"] - terms["prediction"]).pow(2).sum(-1).mean()
    torch.testing.assert_close(
        _grads(loss, out["loss_a"] + out["loss_b"]), _grads(loss, l_a), atol=1e-6, rtol=1e-5
    )

    loss.zeta = 1.0
    out = loss(data.clone())
    assert float(out["loss_a"]) == 0.0
    torch.testing.assert_close(out["loss_b"].detach(), out["l_b"])
    terms = loss.compute_td(data.clone())
    l_b = (terms["preferences"] * (terms["target"] - terms["prediction"])).sum(-1).abs().mean()
    torch.testing.assert_close(
        _grads(loss, out["loss_a"] + out["loss_b"]), _grads(loss, l_b), atol=1e-6, rtol=1e-5
    )


def test_homotopy_schedule_steps_zeta():
    loss = make_loss()
    h = HomotopySchedule(loss, 4)
    assert float(loss.zeta) == 0.0
    h.step(2)
    assert float(loss.zeta) == 0.5
    h.step(10)
    assert float(loss.zeta) == 1.0
    with pytest.raises(ValueError):
        HomotopySchedule(loss, 4, end=2.0)


# ----------------------------------------------------------------------------- priority, input


def test_td_error_feeds_prioritized_buffer():
    loss = make_loss(num_preferences=2)
    rb = TensorDictPrioritizedReplayBuffer(
        alpha=0.7, beta=0.5, storage=LazyTensorStorage(64), batch_size=8
    )
    rb.extend(make_transitions(32, 2))
    batch = rb.sample()
    assert "priority_weight" in batch.keys()
    out = loss(batch)
    assert torch.isfinite(out["loss_a"])
    assert batch["td_error"].shape == (8,)
    rb.update_tensordict_priority(batch)


def test_bad_input_raises():
    loss = make_loss()
    data = make_transitions(2, 2)
    data["preference"] = torch.tensor([[0.5, 0.6], [0.5, 0.5]])
    with pytest.raises(ValueError, match="simplex"):
        loss(data)
    data = make_transitions(2, 2)
    data["next", "agents", "reward"] = torch.zeros(2, 2, 3)
    with pytest.raises(ValueError, match="reward"):
        loss(data)
    with pytest.raises(ValueError, match="at least one preference"):
        EnvelopeMeanFieldLoss(loss.value_network, num_preferences=0, include_own_preference=False)
    with pytest.raises(ValueError, match="tensordict module"):
        EnvelopeMeanFieldLoss(torch.nn.Linear(2, 2))


def test_loss_decreases_on_fixed_batch():
    loss = make_loss(num_preferences=2)
    data = make_transitions(16, 2)
    optim = torch.optim.Adam(loss.parameters(), lr=1e-3)
    first = None
    for _ in range(30):
        out = loss(data.clone())
        total = out["loss_a"] + out["loss_b"]
        first = float(total) if first is None else first
        optim.zero_grad()
        total.backward()
        optim.step()
    assert float(total) < first


# ----------------------------------------------------------------------------- n-step


def test_n_step_target_equals_hand_computation():
    """n = 3, gamma = 0.9 over 7 steps: a termination at t2, a truncation at t5, the batch end."""
    from maif.objectives import NStepReturns

    gamma, M = 0.9, 2
    extra = torch.tensor([[0.1, 0.9], [0.8, 0.2]])
    loss = make_loss(num_preferences=2, preference_sampler=FixedSampler(extra))
    loss.make_value_estimator(gamma=gamma)
    term = torch.zeros(1, 7, 1, dtype=torch.bool)
    trunc = torch.zeros(1, 7, 1, dtype=torch.bool)
    term[0, 2] = trunc[0, 5] = True
    data = make_transitions((1, 7), M, terminated=term, truncated=trunc)
    team = torch.tensor([[1, -1], [2, 0], [4, -2], [8, 0], [1, 1], [2, 2], [3, 3]]).float()
    data["next", "agents", "reward"] = (team / M).unsqueeze(-2).expand(7, M, 2)[None].clone()
    folded = NStepReturns(gamma, 3)(data)
    terms = loss.compute_td(folded)
    assert folded["steps_to_next_obs"].tolist() == [[3, 2, 1, 3, 2, 1, 1]]

    net_keys = [k for k in loss.value_network.in_keys if k != "preference"]

    def boot(t: int, end: int) -> torch.Tensor:
        """Envelope bootstrap [P, K] of row t's preferences at the next state of row end."""
        nxt = data["next"][0, end : end + 1].select(*net_keys)
        return loss.envelope_target(nxt, terms["preferences"][t : t + 1])[0][0]

    zero = torch.zeros(3, 2)
    expected = [
        torch.tensor([1 + 0.9 * 2 + 0.81 * 4, -1 - 0.81 * 2]) + zero,  # ends in the termination
        torch.tensor([2 + 0.9 * 4, -0.9 * 2]) + zero,
        torch.tensor([4.0, -2.0]) + zero,
        torch.tensor([8 + 0.9 + 0.81 * 2, 0.9 + 0.81 * 2]) + 0.729 * boot(3, 5),  # truncation
        torch.tensor([1 + 0.9 * 2, 1 + 0.9 * 2]) + 0.81 * boot(4, 5),
        torch.tensor([2.0, 2.0]) + 0.9 * boot(5, 5),
        torch.tensor([3.0, 3.0]) + 0.9 * boot(6, 6),  # the batch end: bootstrap
    ]
    for t, y in enumerate(expected):
        torch.testing.assert_close(terms["target"][t], y, msg=f"row {t}")


def test_one_step_count_leaves_the_loss_bit_identical():
    loss = make_loss(num_preferences=2)
    data = make_transitions(6, 3)
    torch.manual_seed(0)
    without = loss(data.clone())
    ones = data.clone()
    ones["steps_to_next_obs"] = torch.ones(6, dtype=torch.int64)
    torch.manual_seed(0)
    with_ones = loss(ones)
    for key in ("loss_a", "loss_b", "l_a", "l_b"):
        assert torch.equal(without[key], with_ones[key]), key
    # and the count is read through the loss's key
    loss.set_keys(steps_to_next_obs="k")
    three = data.clone()
    three["k"] = torch.full((6,), 3)
    torch.manual_seed(0)
    assert not torch.equal(loss(three)["l_a"], without["l_a"])


def test_bad_step_counts_raise():
    loss = make_loss(num_preferences=1)
    data = make_transitions(2, 2)
    data["steps_to_next_obs"] = torch.tensor([1, 0])
    with pytest.raises(ValueError, match="'steps_to_next_obs' must be >= 1"):
        loss(data)
    data["steps_to_next_obs"] = torch.tensor([1.0, 2.0])
    with pytest.raises(ValueError, match="one integer step count per transition"):
        loss(data)
