"""``EscapeExploration``: the stall escape as the collectors' behaviour policy."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.collectors import Collector
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

from maif.envs import MAiFEnv, PreferenceTransform, StillCounter, instances_from_maps
from maif.modules import EscapeExploration, exploration_module, make_mfq_policy
from maif.modules.policies import EpsilonGreedy
from maif.solvers.escape import StallEscape
from tests.solvers.test_shield import ConstantQ

WAIT = 4


def stall_td(n: int = 4000) -> TensorDict:
    """``n`` copies of one board: a (off its goal, still 3 steps) beside b (seated), c apart
    and seated; every agent's action is a wait, and 'right' scores highest."""
    scores = torch.tensor([0.0, 1.0, 2.0, 3.0, 0.5]).expand(n, 3, 5)
    return TensorDict(
        {
            "agents": TensorDict(
                {
                    "action": torch.nn.functional.one_hot(torch.full((n, 3), WAIT), 5),
                    "scalar_action_value": scores.clone(),
                    "position": torch.tensor([[0, 0], [0, 1], [5, 5]]).expand(n, 3, 2).clone(),
                    "goal": torch.tensor([[0, 2], [0, 1], [5, 5]]).expand(n, 3, 2).clone(),
                    "still": torch.tensor([[3], [9], [9]]).expand(n, 3, 1).clone(),
                },
                [n, 3],
            )
        },
        [n],
    )


def test_only_the_agents_of_a_stall_draw_and_from_the_networks_ranking():
    td = stall_td()
    before = td["agents", "action"].clone()
    torch.manual_seed(0)
    out = EscapeExploration(StallEscape(patience=3, beta=1.0))(td)["agents", "action"]
    assert out[:, 2].equal(before[:, 2])  # c is in no stall
    for agent in (0, 1):  # a (stuck) and b (its seated neighbour) draw softmax(1 * scores)
        freq = torch.bincount(out[:, agent].argmax(-1), minlength=5).float() / len(out)
        expected = torch.softmax(torch.tensor([0.0, 1.0, 2.0, 3.0, 0.5]), -1)
        assert torch.allclose(freq, expected, atol=0.03)
    assert td["agents", "action"] is out and before[:, :2].eq(before[0, 0]).all()


def test_patience_deterministic_mode_and_categorical_actions():
    td = stall_td(8)
    before = td["agents", "action"].clone()
    rule = EscapeExploration(StallEscape(patience=4, beta=50.0))
    assert rule(td.clone())["agents", "action"].equal(before)  # still 3 < patience 4
    hot = EscapeExploration(StallEscape(patience=3, beta=50.0))
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        assert hot(td.clone())["agents", "action"].equal(before)
    cat = td.clone()
    cat["agents", "action"] = before.argmax(-1)
    out = EscapeExploration(StallEscape(3, 50.0), action_space="categorical")(cat)
    assert out["agents", "action"].tolist() == [[3, 3, WAIT]] * 8  # beta 50: the best, right


def test_errors_name_the_missing_key_and_the_bad_rule():
    with pytest.raises(KeyError, match="still.*StillCounter"):
        EscapeExploration(StallEscape())(stall_td(2).exclude(("agents", "still")))
    with pytest.raises(TypeError, match="StallEscape"):
        EscapeExploration(3)
    with pytest.raises(ValueError, match="action_space"):
        EscapeExploration(StallEscape(), action_space="discrete")


def test_policy_and_trainer_config_build_it():
    from maif.trainers.builders import make_env, make_policy
    from maif.trainers.config import EnvConfig, ExplorationConfig

    net = TensorDictModule(
        ConstantQ([0.0] * 5),
        in_keys=[("agents", "observation")],
        out_keys=[("agents", "action_value")],
    )
    policy = make_policy(net, ExplorationConfig(kind="epsilon", escape=3, escape_beta=0.5))
    assert isinstance(policy.module[-1], EscapeExploration)
    assert policy.module[-1].escape == StallEscape(3, 0.5)
    assert isinstance(exploration_module(policy), EpsilonGreedy)  # the schedule still steps
    greedy = make_mfq_policy(net, exploration="greedy", escape=StallEscape())
    assert not any(isinstance(m, EscapeExploration) for m in greedy.module)
    with pytest.raises(ValueError, match="exploration.escape: escape patience"):
        make_policy(net, ExplorationConfig(escape=0))
    env = make_env(EnvConfig(formation_size=3, num_envs=2), 12, 3, seed=0, still=True)
    assert ("agents", "still") in env.observation_spec.keys(True)
    plain = make_env(EnvConfig(formation_size=3, num_envs=2), 12, 3, seed=0)
    assert ("agents", "still") not in plain.observation_spec.keys(True)


def test_a_collector_with_the_escape_breaks_a_stall_a_waiting_policy_never_breaks():
    # a network that always prefers to wait: a stays at (0, 0), its goal two cells right
    net = TensorDictModule(
        ConstantQ([0.0, 0.0, 0.0, 0.0, 5.0]),
        in_keys=[("agents", "observation")],
        out_keys=[("agents", "action_value")],
    )
    insts = instances_from_maps(
        """
        a.A
        ...
        """
    )

    def collect(escape):
        env = TransformedEnv(
            MAiFEnv(instances=insts, batch_size=[16], max_steps=12), PreferenceTransform(lam=0.5)
        )
        env.append_transform(StillCounter())
        policy = make_mfq_policy(net, exploration="epsilon", eps_init=0.0, escape=escape)
        collector = Collector(
            env,
            policy,
            frames_per_batch=16 * 12,
            total_frames=16 * 12,
            auto_register_policy_transforms=False,
        )
        torch.manual_seed(0)
        batch = next(iter(collector))
        collector.shutdown()
        return batch

    waiting = collect(None)
    assert waiting["agents", "action"].argmax(-1).eq(WAIT).all()
    escaped = collect(StallEscape(patience=2, beta=0.01))  # near-uniform draws once stuck
    still = escaped["agents", "still"].squeeze(-1)
    moves = escaped["agents", "action"].argmax(-1).ne(WAIT)
    assert moves.any() and still[moves].ge(2).all()  # only after the patience
    assert escaped["next", "agents", "still"].max() >= 2
