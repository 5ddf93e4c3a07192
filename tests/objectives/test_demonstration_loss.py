"""DemonstrationMarginLoss: hand-computed DQfD margins, keys, composition with the envelope loss."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn

from maif.modules import MFQNetwork, make_mfq_value_network
from maif.objectives import DemonstrationMarginLoss, EnvelopeMeanFieldLoss, TeamMean
from tests.objectives.mock_batch import make_transitions

pytestmark = pytest.mark.filterwarnings("ignore:No target network updater")


class TableQ(nn.Module):
    """``Q = w * q_in``: a value network whose Q-values are given by the batch."""

    def __init__(self) -> None:
        super().__init__()
        self.w = nn.Parameter(torch.tensor(1.0))

    def forward(self, q_in: torch.Tensor, preference: torch.Tensor) -> torch.Tensor:
        return self.w * q_in


def table_net() -> TensorDictModule:
    return TensorDictModule(
        TableQ(),
        in_keys=[("agents", "q_in"), "preference"],
        out_keys=[("agents", "action_value")],
    )


def hand_batch() -> TensorDict:
    """3 rows, M = 2, A = 3, K = 2; rows 0 and 2 are demonstrations.

    row 0, omega = (.5, .5): agent 0 scal [1, 1, 0], a_E = 0 -> max(1, 1.8, 0.8) - 1 = 0.8;
                             agent 1 scal [0, 3, 1], a_E = 1 -> max(0.8, 3, 1.8) - 3 = 0.
    row 1: collected -> 0.
    row 2, omega = (1, 0):   agent 0 scal [0, 1, .5], a_E = 2 -> max(0.8, 1.8, 0.5) - 0.5 = 1.3;
                             agent 1 scal [0, 0, 0],  a_E = 0 -> 0.8.
    """
    q = torch.zeros(3, 2, 3, 2)
    q[0, 0] = torch.tensor([[1.0, 1.0], [2.0, 0.0], [0.0, 0.0]])
    q[0, 1] = torch.tensor([[0.0, 0.0], [4.0, 2.0], [1.0, 1.0]])
    q[1] = torch.randn(2, 3, 2) * 10  # not a demo: must not matter
    q[2, 0] = torch.tensor([[0.0, 5.0], [1.0, 0.0], [0.5, 9.0]])
    expert = torch.tensor([[0, 1], [2, 2], [2, 0]])
    return TensorDict(
        {
            "preference": torch.tensor([[0.5, 0.5], [0.3, 0.7], [1.0, 0.0]]),
            "demo": torch.tensor([[True], [False], [True]]),
            "agents": TensorDict({"q_in": q, "action": nn.functional.one_hot(expert, 3)}, [3, 2]),
        },
        [3],
    )


def test_hand_computed_margins_sum_and_mean():
    data = hand_batch()
    terms = DemonstrationMarginLoss(table_net()).margin_terms(data)
    torch.testing.assert_close(terms["j_e"], torch.tensor([0.8, 0.0, 2.1]))
    out = DemonstrationMarginLoss(table_net(), reduction="sum")(data)
    torch.testing.assert_close(out["loss_demo"], torch.tensor(2.9))
    out = DemonstrationMarginLoss(table_net())(data)  # mean over all 3 rows
    torch.testing.assert_close(out["loss_demo"], torch.tensor(2.9 / 3))
    torch.testing.assert_close(out["demo_fraction"], torch.tensor(2 / 3))
    torch.testing.assert_close(out["demo_accuracy"], torch.tensor(3 / 4))
    out = DemonstrationMarginLoss(table_net(), reduction="none", weight=2.0)(data)
    torch.testing.assert_close(out["loss_demo"], torch.tensor([1.6, 0.0, 4.2]))


def test_margin_value_and_team_reduction():
    data = hand_batch()
    terms = DemonstrationMarginLoss(table_net(), margin=0.1).margin_terms(data)
    # row 0: agent 0 max(1, 1.1, 0.1) - 1 = 0.1, agent 1 0; row 2: 1.1 - 0.5 + 0.1 = 0.7
    torch.testing.assert_close(terms["j_e"], torch.tensor([0.1, 0.0, 0.7]))
    terms = DemonstrationMarginLoss(table_net(), team_reduction=TeamMean()).margin_terms(data)
    torch.testing.assert_close(terms["j_e"], torch.tensor([0.4, 0.0, 1.05]))


def test_gradient_only_through_demo_rows():
    net = table_net()
    DemonstrationMarginLoss(net, reduction="sum")(hand_batch())["loss_demo"].backward()
    # only row 2 / agent 0 depends on w: (w + 0.8) - 0.5 w -> d/dw = 0.5
    torch.testing.assert_close(net.module.w.grad, torch.tensor(0.5))


def test_no_demo_rows_gives_zero():
    data = hand_batch()
    loss = DemonstrationMarginLoss(table_net())
    out = loss(data.exclude("demo"))
    assert float(out["loss_demo"]) == 0.0 and float(out["demo_fraction"]) == 0.0
    assert torch.isnan(out["demo_accuracy"])
    data["demo"] = torch.zeros(3, 1, dtype=torch.bool)
    assert float(loss(data)["loss_demo"]) == 0.0


def test_set_keys():
    data = hand_batch()
    data["is_demo"] = data["demo"]
    del data["demo"]
    loss = DemonstrationMarginLoss(table_net(), reduction="sum")
    loss.set_keys(demo="is_demo")
    assert "is_demo" in loss.in_keys
    torch.testing.assert_close(loss(data)["loss_demo"], torch.tensor(2.9))
    with pytest.raises(ValueError, match="not an accepted tensordict key"):
        loss.set_keys(not_a_key="x")
    loss.set_keys(preference="other")
    with pytest.raises(ValueError, match="does not read the preference key"):
        loss(data)


def test_bad_input_raises():
    loss = DemonstrationMarginLoss(table_net())
    data = hand_batch()
    data["demo"] = data["demo"].float()
    with pytest.raises(ValueError, match="must be bool"):
        loss(data)
    data = hand_batch()
    data["agents", "action"][0, 1] = torch.tensor([1, 1, 0])
    with pytest.raises(ValueError, match="agent 1 in demo row 0 is not one-hot"):
        loss(data)
    data = hand_batch()
    data["preference"][2] = torch.tensor([0.9, 0.9])
    with pytest.raises(ValueError, match="simplex"):
        loss(data)
    with pytest.raises(ValueError, match="margin"):
        DemonstrationMarginLoss(table_net(), margin=-1.0)
    with pytest.raises(ValueError, match="reduction"):
        DemonstrationMarginLoss(table_net(), reduction="max")


def test_composes_with_envelope_loss():
    """One network, two losses, one optimizer: the margin term makes a_E the greedy action."""
    torch.manual_seed(0)
    net = make_mfq_value_network(MFQNetwork())
    envelope = EnvelopeMeanFieldLoss(net, num_preferences=2)
    envelope.make_value_estimator(gamma=0.9)
    margin = DemonstrationMarginLoss(net)
    ids = {id(p) for p in envelope.value_network_params.values(True, True)}
    assert ids == {id(p) for p in margin.value_network_params.values(True, True)}
    data = make_transitions(8, 3)
    data["demo"] = torch.tensor([True, False] * 4)[:, None]
    opt = torch.optim.Adam(envelope.value_network_params.values(True, True), lr=3e-3)
    first = None
    for _ in range(150):
        out = envelope(data).update(margin(data))
        total = sum(v for k, v in out.items() if k.startswith("loss_"))
        assert set(k for k in out.keys() if k.startswith("loss_")) == {
            "loss_a",
            "loss_b",
            "loss_demo",
        }
        first = float(out["loss_demo"].detach()) if first is None else first
        opt.zero_grad()
        total.backward()
        opt.step()
    out = margin(data)
    assert float(out["loss_demo"].detach()) < 0.2 * first
    assert float(out["demo_accuracy"]) == 1.0


def stall_row(action: str) -> TensorDict:
    """One demo row of a stall played on a string map, with ``action`` demonstrated.

    ``a`` must pass ``b`` in a corridor, and ``b`` sits on its goal ``B`` from step 2 on; ``c``
    reaches its goal in the corridor below. After five steps ``a`` has stood still for 3 (its
    moves into ``b`` are reverted), ``b`` too, ``c`` for 1.
    """
    from torchrl.envs import TransformedEnv

    from maif.envs import MAiFEnv, StillCounter, instances_from_maps, parse_actions

    env = TransformedEnv(
        MAiFEnv(
            instances=instances_from_maps(
                """
                #######
                #ab.BA#
                #######
                #c...C#
                #######
                """
            ),
            batch_size=[1],
        ),
        StillCounter(),
    )
    td = env.reset()
    for moves in ("RRR", "RRR", "RWR", "RWR", "WWW"):
        td.set(("agents", "action"), parse_actions(moves))
        td = env.step(td)["next"].clone()
    assert td["agents", "still"].squeeze(-1).tolist() == [[3, 3, 1]]
    row = td.select(("agents", "observation"), ("agents", "relative_position"), ("agents", "still"))
    row["agents", "action"] = parse_actions(action)
    row["agents", "q_in"] = torch.zeros(1, 3, 5, 2)  # every Q 0: each agent's term is the margin
    row["preference"] = torch.tensor([[0.5, 0.5]])
    row["demo"] = torch.tensor([[True]])
    return row


def test_stall_rule_drops_the_waits_and_weights_the_moves_of_a_stall():
    from maif.solvers.escape import StallEscape

    loss = DemonstrationMarginLoss(table_net(), stall=StallEscape(patience=3), stall_weight=4.0)
    assert ("agents", "still") in loss.in_keys
    # a (stuck) and b (seated next to it) are in the stall, c (seated apart) is not
    weights = loss.stall_weights(stall_row("WRW"))
    assert weights.tolist() == [[0.0, 4.0, 1.0]]  # a's wait 0, b's move 4, c's wait 1
    torch.testing.assert_close(loss.margin_terms(stall_row("WRW"))["j_e"], torch.tensor([4.0]))
    torch.testing.assert_close(  # b waits too: only c's margin is left
        loss.margin_terms(stall_row("WWW"))["j_e"], torch.tensor([0.8])
    )
    torch.testing.assert_close(  # a patience of 4: nobody is in a stall yet
        DemonstrationMarginLoss(table_net(), stall=StallEscape(patience=4)).margin_terms(
            stall_row("WRW")
        )["j_e"],
        torch.tensor([2.4]),
    )
    plain = DemonstrationMarginLoss(table_net()).margin_terms(stall_row("WRW"))
    torch.testing.assert_close(plain["j_e"], torch.tensor([2.4]))


def test_goal_margin_is_the_margin_of_the_seated_agents():
    from maif.solvers.escape import StallEscape

    # a is off its goal, b and c sit on theirs; every Q is 0, so each term is the agent's margin
    seated = DemonstrationMarginLoss(table_net(), goal_margin=0.1)
    assert ("agents", "observation") in seated.in_keys
    assert seated.on_goal(stall_row("WRW")).tolist() == [[False, True, True]]
    torch.testing.assert_close(seated.margins(stall_row("WRW")), torch.tensor([[0.8, 0.1, 0.1]]))
    torch.testing.assert_close(seated.margin_terms(stall_row("WRW"))["j_e"], torch.tensor([1.0]))
    with_stall = DemonstrationMarginLoss(  # a's wait 0, b's move 4 * 0.1, c's wait 0.1
        table_net(), stall=StallEscape(3), stall_weight=4.0, goal_margin=0.1
    )
    torch.testing.assert_close(
        with_stall.margin_terms(stall_row("WRW"))["j_e"], torch.tensor([0.5])
    )
    with pytest.raises(KeyError, match="'agents', 'observation'"):
        seated.margin_terms(stall_row("WRW").exclude(("agents", "observation")))
    with pytest.raises(ValueError, match="goal_margin must be >= 0"):
        DemonstrationMarginLoss(table_net(), goal_margin=-0.1)


def test_stall_rule_needs_the_counts():
    from maif.solvers.escape import StallEscape

    loss = DemonstrationMarginLoss(table_net(), stall=StallEscape(3))
    with pytest.raises(KeyError, match="'agents', 'still'.*StillCounter"):
        loss.margin_terms(stall_row("WRW").exclude(("agents", "still")))
    with pytest.raises(TypeError, match="StallEscape"):
        DemonstrationMarginLoss(table_net(), stall=3)
    with pytest.raises(ValueError, match="stall_weight must be >= 0"):
        DemonstrationMarginLoss(table_net(), stall=StallEscape(3), stall_weight=-1.0)
