"""Preference-conditioned policies: scalarisation, greedy, Boltzmann, epsilon, a Collector."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.collectors import Collector
from torchrl.envs.utils import ExplorationType, set_exploration_type

from maif.modules import (
    BoltzmannExploration,
    EpsilonGreedy,
    GreedyAction,
    Scalarize,
    YieldExploration,
    exploration_module,
    make_mfq_policy,
    make_mfq_value_network,
)
from maif.objectives import EnvelopeMeanFieldLoss
from tests.modules.mock_env import MockMAiFEnv

pytestmark = pytest.mark.filterwarnings("ignore:No target network updater")


def q_td(q: torch.Tensor, pref: torch.Tensor) -> TensorDict:
    B, M = q.shape[:2]
    return TensorDict({"preference": pref, "agents": TensorDict({"action_value": q}, [B, M])}, [B])


class FixedQ(torch.nn.Module):
    """A 'value network' returning fixed vector Q-values."""

    def __init__(self, q: torch.Tensor) -> None:
        super().__init__()
        self.register_buffer("q", q)

    def forward(self, preference: torch.Tensor) -> torch.Tensor:
        return self.q


def fixed_policy(q: torch.Tensor, **kwargs):
    value_net = TensorDictModule(
        FixedQ(q), in_keys=["preference"], out_keys=[("agents", "action_value")]
    )
    return make_mfq_policy(value_net, **kwargs)


def test_scalarize_and_greedy_follow_preference():
    # action 0 is best for objective 0, action 1 for objective 1
    q = torch.zeros(2, 1, 5, 2)
    q[:, :, 0, 0] = 1.0
    q[:, :, 1, 1] = 1.0
    td = q_td(q, torch.tensor([[0.9, 0.1], [0.1, 0.9]]))
    td = GreedyAction()(Scalarize()(td))
    assert td["agents", "action"].argmax(-1)[:, 0].tolist() == [0, 1]
    assert td["agents", "action"].sum(-1).eq(1).all()
    torch.testing.assert_close(td["agents", "chosen_action_value"], torch.full((2, 1, 1), 0.9))


def test_exploration_off_in_deterministic_mode():
    q = torch.randn(3, 4, 5, 2)
    pref = torch.tensor([[0.5, 0.5]] * 3)
    greedy = fixed_policy(q, exploration="greedy")(q_td(q, pref))["agents", "action"]
    for kind in ("boltzmann", "epsilon"):
        policy = fixed_policy(q, exploration=kind, beta_init=0.0, eps_init=1.0)
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            a = policy(q_td(q, pref))["agents", "action"]
        assert torch.equal(a, greedy)


def test_boltzmann_matches_softmax():
    v = torch.tensor([0.0, 1.0, 2.0, 0.5, -1.0])
    beta = 1.5
    n = 20000
    td = TensorDict(
        {"agents": TensorDict({"scalar_action_value": v.expand(n, 1, 5).clone()}, [n, 1])}, [n]
    )
    with set_exploration_type(ExplorationType.RANDOM):
        a = BoltzmannExploration(beta)(td)["agents", "action"]
    freq = a.float().mean((0, 1))
    torch.testing.assert_close(freq, torch.softmax(beta * v, -1), atol=0.015, rtol=0.0)


def test_boltzmann_schedule_and_epsilon_extremes():
    b = BoltzmannExploration(0.5, 8.0, annealing_num_steps=4)
    b.step(2)
    assert float(b.beta) == pytest.approx(2.0)
    b.step(10)
    assert float(b.beta) == pytest.approx(8.0)
    e = EpsilonGreedy(1.0, 0.0, annealing_num_steps=10)
    e.step(5)
    assert float(e.epsilon) == pytest.approx(0.5)
    a = torch.nn.functional.one_hot(torch.zeros(4000, 1, dtype=torch.long), 5)
    td = TensorDict({"agents": TensorDict({"action": a}, [4000, 1])}, [4000])
    e.step(5)  # epsilon = 0: greedy kept
    assert torch.equal(e(td.clone())["agents", "action"], a)
    full = EpsilonGreedy(1.0)(td.clone())["agents", "action"]
    assert full.sum(-1).eq(1).all()
    assert full.float().mean((0, 1)).min() > 0.15
    with pytest.raises(ValueError):
        EpsilonGreedy(1.5)
    with pytest.raises(ValueError):
        make_mfq_policy(make_mfq_value_network(), exploration="softmax")


def test_guided_epsilon_follows_the_first_shortest_move():
    N = 4000
    obs = torch.zeros(N, 2, 6, 9, 9, dtype=torch.uint8)
    obs[:, 0, 3, 4, 4] = obs[:, 0, 5, 4, 4] = 1  # agent 0: down and right are shortest
    obs[:, 0, 2, 4, 3] = 1  # a channel off the centre cell is ignored
    # agent 1 has no shortest move: it is on its goal
    a = torch.nn.functional.one_hot(torch.full((N, 2), 2), 5)
    td = TensorDict({"agents": TensorDict({"action": a, "observation": obs}, [N, 2])}, [N])
    guided = EpsilonGreedy(1.0, guide=1.0)(td.clone())["agents", "action"].argmax(-1)
    assert guided[:, 0].eq(1).all() and guided[:, 1].eq(4).all()
    half = EpsilonGreedy(1.0, guide=0.5)(td.clone())["agents", "action"].argmax(-1)[:, 0]
    share = half.eq(1).float().mean()  # 0.5 guided + 0.5 * 1/5 uniform
    assert 0.55 < share < 0.65
    assert half.ne(1).any()
    with pytest.raises(ValueError, match="guide"):
        EpsilonGreedy(1.0, guide=1.5)


def test_policy_in_collector_and_loss_on_its_batch():
    env = MockMAiFEnv(B=2, M=3, max_steps=4)
    value_net = make_mfq_value_network()
    policy = make_mfq_policy(value_net, exploration="boltzmann", beta_init=1.0)
    collector = Collector(
        env, policy, frames_per_batch=8, total_frames=16, auto_register_policy_transforms=False
    )
    batches = []
    for data in collector:
        batches.append(data)
    collector.shutdown()
    data = batches[0].reshape(-1)
    assert data["agents", "action"].shape[-2:] == (3, 5)
    assert data["agents", "action"].sum(-1).eq(1).all()
    loss = EnvelopeMeanFieldLoss(value_net, num_preferences=2)
    out = loss(data)
    (out["loss_a"] + out["loss_b"]).backward()
    assert data["td_error"].shape == data.batch_size


YIELD_MAP = """
c....
#####
Bab..
"""  # a sits on its goal in b's corridor; c is on its goal with no one near


def yield_td(n: int) -> TensorDict:
    from maif.envs import MAiFEnv, instances_from_maps

    env = MAiFEnv(instances=instances_from_maps(*[YIELD_MAP] * n), batch_size=[n])
    td = env.reset()
    wait = torch.nn.functional.one_hot(torch.full((n, 3), 4), 5)
    td["agents", "action"] = wait
    return td


def test_yield_moves_only_finished_agents_next_to_a_stuck_one():
    td = yield_td(2000)
    assert YieldExploration.blocking(td["agents", "position"], td["agents", "goal_distance"])[
        0
    ].tolist() == [True, False, False]
    before = td["agents", "action"].clone()
    out = YieldExploration(1.0)(td.clone())["agents", "action"].argmax(-1)
    assert out[:, 1:].eq(4).all()  # b (off its goal) and c (no stuck neighbour) keep waiting
    counts = torch.bincount(out[:, 0], minlength=5)
    assert counts[4] == 0 and counts[:4].min() > 400  # a: one of the four moves, never a wait
    half = YieldExploration(0.5)(td.clone())["agents", "action"].argmax(-1)[:, 0]
    assert 0.45 < half.ne(4).float().mean() < 0.55
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        assert YieldExploration(1.0)(td.clone())["agents", "action"].equal(before)
    cat = td.clone()
    cat["agents", "action"] = before.argmax(-1)
    moved = YieldExploration(1.0, action_space="categorical")(cat)["agents", "action"]
    assert moved.shape == (2000, 3) and moved[:, 0].lt(4).all() and moved[:, 1:].eq(4).all()
    with pytest.raises(ValueError, match="yield_prob"):
        YieldExploration(1.5)


def test_yield_follows_the_exploration_and_keeps_its_schedule():
    from maif.trainers.builders import make_policy
    from maif.trainers.config import ExplorationConfig

    net = make_mfq_value_network()
    policy = make_policy(net, ExplorationConfig(kind="epsilon", yield_prob=0.1))
    assert isinstance(policy.module[-1], YieldExploration)
    assert isinstance(exploration_module(policy), EpsilonGreedy)
    assert not any(
        isinstance(m, YieldExploration)
        for m in make_mfq_policy(net, exploration="greedy", yield_prob=0.1).module
    )
    plain = make_policy(net, ExplorationConfig())
    assert exploration_module(plain) is plain.module[-1]
    assert isinstance(plain.module[-1], BoltzmannExploration)
