"""The execution-time stall escape (``maif.solvers.escape``) and its rollout / solver options.

Golden cases are string maps (``maif.envs.parse_map``): a lowercase letter is an agent, its
uppercase letter its goal; an agent without an uppercase letter sits on its goal.
"""

from __future__ import annotations

import pytest
import torch
from tensordict.nn import TensorDictModule

from maif.envs import InstanceGenerator, instances_from_maps, parse_map
from maif.evaluation.solvers import make_solver
from maif.solvers import Instance, validate_solution
from maif.solvers.escape import StallEscape, make_escape
from maif.solvers.learned import MFCEQSolver, load_policy_network
from maif.solvers.rollout import policy_rollout
from tests.solvers.test_shield import ConstantQ


def escaping(text: str, still: list[int], patience: int = 3) -> str:
    """The letters of the agents of ``text`` that the rule makes sample, given each agent's
    steps without a move (``still``, in letter order)."""
    m = parse_map(text)
    M = m["starts"].shape[0]
    hot = StallEscape(patience).escaping(m["starts"][None], m["goals"][None], torch.tensor([still]))
    return "".join(chr(ord("a") + i) for i in range(M) if hot[0, i])


def test_a_stuck_agent_and_its_seated_neighbours_sample():
    # a waits in front of b (seated); c (seated) is 4-adjacent to b only, d (seated) too far
    text = """
        ab..A
        .c...
        ....d
    """
    assert escaping(text, [3, 9, 9, 9]) == "ab"
    assert escaping(text, [2, 9, 9, 9]) == ""  # not yet stuck: patience 3
    assert escaping(text, [2, 9, 9, 9], patience=2) == "ab"


def test_a_diagonal_neighbour_or_one_that_moves_does_not_sample():
    text = """
        a...A
        .b...
    """
    assert escaping(text, [5, 5]) == "a"  # b is a diagonal neighbour of a
    text = """
        ab.BA
    """
    assert escaping(text, [5, 0]) == "a"  # b is off its goal and moving: not seated, not stuck
    assert escaping(text, [5, 5]) == "ab"  # both stuck


def test_agents_on_their_goals_are_never_stuck_and_batches_do_not_mix():
    assert escaping("ab", [9, 9]) == ""  # both seated, nobody stuck
    rule = StallEscape(patience=1)
    positions = torch.tensor([[[0, 0], [4, 4]], [[0, 1], [4, 4]]])
    goals = torch.tensor([[[0, 5], [4, 4]], [[0, 1], [4, 4]]])
    # env 0: agent 0 stuck; agent 0 of env 1 sits in the adjacent cell, but in another env
    hot = rule.escaping(positions, goals, torch.ones(2, 2, dtype=torch.int64))
    assert hot.tolist() == [[True, False], [False, False]]


def test_actions_replace_only_the_escaping_agents_and_leave_the_input_alone():
    rule = StallEscape(beta=2.0)
    action = torch.nn.functional.one_hot(torch.tensor([[4, 4, 4]]), 5)
    before = action.clone()
    scores = torch.zeros(1, 3, 5)
    hot = torch.tensor([[True, False, True]])
    torch.manual_seed(0)
    seen = set()
    for _ in range(200):
        out = rule.actions(action, scores, hot)
        assert out.sum(-1).tolist() == [[1, 1, 1]] and out.dtype == action.dtype
        assert out[0, 1].argmax().item() == 4  # not escaping: the policy's action
        seen |= set(out[0, [0, 2]].argmax(-1).tolist())
    assert seen == {0, 1, 2, 3, 4}  # equal scores: every action is drawn
    assert torch.equal(action, before)
    # a large inverse temperature draws the best-scored action
    peaked = torch.tensor([[[0.0, 0.0, 1.0, 0.0, 0.0]] * 3])
    out = StallEscape(beta=1e4).actions(action, peaked, hot)
    assert out.argmax(-1).tolist() == [[2, 4, 2]]
    assert torch.equal(rule.actions(action, scores, torch.zeros(1, 3, dtype=torch.bool)), action)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"patience": 0}, "escape patience must be an integer >= 1"),
        ({"patience": 2.0}, "escape patience must be an integer >= 1"),
        ({"patience": True}, "escape patience must be an integer >= 1"),
        ({"beta": 0.0}, "escape beta must be a finite number > 0"),
        ({"beta": float("inf")}, "escape beta must be a finite number > 0"),
        ({"beta": float("nan")}, "escape beta must be a finite number > 0"),
        ({"beta": "2"}, "escape beta must be a finite number > 0"),
    ],
)
def test_bad_settings_are_clear_errors(kwargs, message):
    with pytest.raises(ValueError, match=message):
        StallEscape(**kwargs)


def test_solver_options_build_the_rule_and_name_themselves_in_errors():
    assert make_escape(None) is None
    assert make_escape(4, 1) == StallEscape(4, 1.0)
    assert MFCEQSolver(max_steps=8).escape is None
    assert MFCEQSolver(max_steps=8, escape=2, escape_beta=3).escape == StallEscape(2, 3.0)
    assert make_solver("mfceq", escape=3).escape == StallEscape(3, 2.0)
    with pytest.raises(ValueError, match="solver.escape: escape patience must be an integer"):
        make_solver("mfceq", escape=0)
    with pytest.raises(ValueError, match="solver.escape: escape beta must be a finite"):
        make_solver("mfceq", escape=3, escape_beta=-1.0)
    net, _ = load_policy_network(MFCEQSolver().checkpoint)
    with pytest.raises(TypeError, match="escape must be a maif.solvers.escape.StallEscape"):
        policy_rollout(net, instances_from_maps("a.A"), max_steps=2, escape=3)


# ------------------------------------------------------------------------------ rollouts


#: Waiting is the best action, by a margin that the greedy policy always keeps and the
#: escape's beta 2 mostly does not (each move about 0.15, waiting 0.4).
WAITER = TensorDictModule(
    ConstantQ([0.0, 0.0, 0.0, 0.0, 0.5]),
    in_keys=[("agents", "observation")],
    out_keys=[("agents", "action_value")],
)


def test_escape_lifts_a_stall_only_after_its_patience():
    insts = instances_from_maps("a..A")
    pure = policy_rollout(WAITER, insts, max_steps=128)
    assert pure["success"].tolist() == [False]  # the policy waits forever
    rule = StallEscape(patience=4)
    out = policy_rollout(WAITER, insts, max_steps=128, escape=rule, seed=1)
    assert out["success"].tolist() == [True]
    path = out["paths"][0, 0]
    assert (path[:5] == path[0]).all()  # no draw before 4 steps without a move
    assert path[int(out["makespan"][0])].tolist() == [0, 3]
    again = policy_rollout(WAITER, insts, max_steps=128, escape=rule, seed=1)
    assert torch.equal(again["paths"], out["paths"])  # seeded: the same paths
    validate_solution(Instance.from_tensordict(insts, 0), path[None, : out["makespan"][0] + 1])


def test_finished_envs_sit_out_of_the_escape():
    # the second instance is solved at once; the first needs the escape; both run together
    insts = instances_from_maps("a..A", "a...")
    out = policy_rollout(WAITER, insts, max_steps=128, escape=StallEscape(1), seed=3)
    assert out["success"].tolist() == [True, True]
    assert out["makespan"][1].item() == 1
    assert (out["paths"][1, 0] == torch.tensor([0, 0])).all()  # it never moved


def test_the_escape_follows_its_envs_when_the_rollout_drops_the_finished_ones():
    # two of three instances are solved at step 1, so the rollout goes on with the third
    # only (MAiFEnv.subset): its stall counters must go with it, and its draws (the only
    # ones: the policy is greedy) are those of the instance rolled out alone
    rule = StallEscape(patience=4)
    insts = instances_from_maps("a...", "a..A", "a...")
    out = policy_rollout(WAITER, insts[torch.tensor([0, 2, 1])], max_steps=128, escape=rule)
    alone = policy_rollout(WAITER, insts[1:2], max_steps=128, escape=rule)
    assert out["success"].tolist() == [True, True, True]
    T = int(alone["makespan"][0])
    assert out["makespan"].tolist() == [1, 1, T]
    assert torch.equal(out["paths"][2, :, : T + 1], alone["paths"][0])


def test_escape_with_the_shield_never_collides():
    insts = InstanceGenerator(12, 3, 6, seed=4).sample(3)
    out = policy_rollout(
        WAITER, insts, max_steps=64, escape=StallEscape(1, 0.5), shield="pibt", seed=2
    )
    assert out["collisions"].tolist() == [0, 0, 0]
    moved = (out["paths"][:, :, 1:] != out["paths"][:, :, :1]).any(-1).any(-1)
    assert moved.any()  # the escape moved agents that the policy keeps waiting


@pytest.mark.slow
def test_maif_evaluate_solver_escape(tmp_path):
    from maif.data import load_solutions, save_instances
    from maif.evaluation.cli import evaluate_main

    insts = InstanceGenerator(12, 3, 3, seed=2).sample(2)
    save_instances(insts, tmp_path / "inst")
    common = [f"instances={tmp_path / 'inst'}", "progress=false", "solver.max_steps=48"]
    argv = ["solver=mfceq", "solver.escape=3", "solver.escape_beta=2", *common]
    assert evaluate_main([*argv, f"out={tmp_path / 'escape'}"]) == 0
    _, _, summary = load_solutions(tmp_path / "escape")
    assert summary["num_instances"] == 2
    with pytest.raises(ValueError, match="solver.escape: escape patience"):
        evaluate_main(["solver=mfceq", "solver.escape=0", f"out={tmp_path / 'x'}", *common])
