"""Golden tests of the MAiF rules (DESIGN §1) on string maps, POGEMA style.

``.`` free, ``#`` obstacle, ``a``..``z`` agents, ``A``..``Z`` their goals; actions are scripted
with ``U D L R W`` per agent; every expected position, flag and reward is written out.
"""

from __future__ import annotations

import pytest
import torch

from maif.envs import MAiFEnv, instances_from_maps, parse_actions, parse_map, render_map

MOVE, HIT, GOAL = -0.075, -0.5, 3.0


BACKEND = "torch"


@pytest.fixture(autouse=True, params=["torch", "numba"])
def backend(request):
    """Every golden test runs on both step backends (``make_env`` reads ``BACKEND``)."""
    global BACKEND
    BACKEND = request.param
    yield request.param
    BACKEND = "torch"


def make_env(*maps: str, **kwargs) -> MAiFEnv:
    kwargs.setdefault("backend", BACKEND)
    return MAiFEnv(instances=instances_from_maps(*maps), batch_size=[len(maps)], **kwargs)


def run(env: MAiFEnv, *steps: str | tuple[str, ...]):
    """Reset, then play scripted steps; returns the list of "next" tensordicts."""
    td = env.reset()
    outs = []
    for moves in steps:
        moves = (moves,) if isinstance(moves, str) else moves
        td.set(("agents", "action"), parse_actions(*moves))
        td = env.step(td)
        outs.append(td["next"])
        td = td["next"].clone()
    return outs


def board(env: MAiFEnv, out, b: int = 0) -> str:
    return render_map(env.grid[b], out["agents", "position"][b])


def cost(out, b: int = 0) -> list[float]:
    return [round(v, 4) for v in out["agents", "reward"][b, :, 0].tolist()]


def test_obstacle_and_border_bumps():
    env = make_env(
        """
        a#A
        ...
        Bb.
        """
    )
    (out,) = run(env, "RD")
    # a bumps into the obstacle, b into the bottom border
    assert board(env, out) == "a#.\n...\n.b."
    assert cost(out) == [HIT, HIT]
    (out,) = run(env, "UL")  # a off the top border; b moves
    assert board(env, out) == "a#.\n...\nb.."
    assert cost(out) == [HIT, MOVE]


def test_swap_both_stay():
    env = make_env("abBA")
    (out,) = run(env, "RL")
    assert board(env, out) == "ab.."
    assert cost(out) == [HIT, HIT]


def test_vertex_tie_goes_to_lowest_index():
    env = make_env(
        """
        .b.
        a.c
        """
    )
    (out,) = run(env, "RDL")  # all three claim (1, 1)
    assert board(env, out) == ".b.\n.ac"
    assert cost(out) == [MOVE, HIT, HIT]


def test_vertex_tie_lowest_index_even_when_listed_last():
    env = make_env("b.a")
    (out,) = run(env, "LR")  # a is index 0, on the right
    assert board(env, out) == "ba."
    assert cost(out) == [MOVE, HIT]


def test_moving_into_a_stayer_is_reverted():
    env = make_env("ab.A")  # b waits on its own goal (its start)
    (out,) = run(env, "RW")
    assert board(env, out) == "ab.."
    assert cost(out) == [HIT, 0.0]


def test_moving_into_a_blocked_agent_is_reverted():
    env = make_env("ab#\nA..")
    (out,) = run(env, "RR")  # b bumps the obstacle and stays, so a is reverted
    assert board(env, out) == "ab#\n..."
    assert cost(out) == [HIT, HIT]


def test_revert_chain():
    env = make_env(
        """
        abcd.
        ....#
        ABCD.
        """
    )
    # d waits, so c's move into d's cell is reverted, which reverts b, which reverts a
    (out,) = run(env, "RRRW")
    assert board(env, out) == "abcd.\n....#\n....."
    assert cost(out) == [HIT, HIT, HIT, MOVE]


def test_revert_chain_with_a_tie_at_the_head():
    env = make_env(
        """
        abc.
        ...d
        """
    )
    # c and d tie for (0, 3): c (index 2) wins; b follows c; a follows b.
    (out,) = run(env, "RRRU")
    assert board(env, out) == ".abc\n...d"
    assert cost(out) == [MOVE, MOVE, MOVE, HIT]
    env = make_env(
        """
        bcd.
        ...a
        """
    )
    # a (index 0) wins (0, 3) over d; d reverts, so c and b revert too
    (out,) = run(env, "URRR")
    assert board(env, out) == "bcda\n...."
    assert cost(out) == [MOVE, HIT, HIT, HIT]


def test_following_into_a_vacated_cell():
    env = make_env("ab..")
    (out,) = run(env, "RR")
    assert board(env, out) == ".ab."
    assert cost(out) == [MOVE, MOVE]


def test_rotation_cycle_is_legal():
    # the smallest rotation on a 4-neighbour grid is a 2x2 block of 4 agents (grid graphs are
    # bipartite, so no 3-cycle of cells exists); a 3-agent train around an empty cell follows.
    env = make_env(
        """
        ab
        dc
        """
    )
    (out,) = run(env, "RDLU")
    assert board(env, out) == "da\ncb"
    assert cost(out) == [MOVE] * 4
    env = make_env(
        """
        ab
        .c
        """
    )
    (out,) = run(env, "DLU")  # a -> empty, b -> a's cell, c -> b's cell
    assert board(env, out) == "bc\na."
    assert cost(out) == [MOVE] * 3


def test_rewards_each_case():
    env = make_env(
        """
        a.A.
        #..b
        B...
        """
    )
    # a moves (collision-free), b waits off its goal
    out1, out2, out3 = run(env, "RW", "RL", "WL")
    assert cost(out1) == [MOVE, MOVE]
    # a reaches its goal (not all agents are there), b moves
    assert cost(out2) == [MOVE, MOVE]
    # a waits on its goal: 0; b moves
    assert cost(out3) == [0.0, MOVE]


def test_all_on_goal_gives_three_to_everyone_and_terminates():
    env = make_env(
        """
        a.A
        b.B
        """
    )
    out1, out2 = run(env, "RR", "RR")
    assert cost(out1) == [MOVE, MOVE]
    assert not out1["terminated"].any()
    assert cost(out2) == [GOAL, GOAL]
    assert out2["terminated"].all() and out2["done"].all() and not out2["truncated"].any()
    assert out2["agents", "terminated"].all() and out2["agents", "done"].all()


def test_collision_reward_when_all_agents_end_on_goal_is_three():
    # b bumps the border while standing on its goal; a arrives: everyone is on goal
    env = make_env("a.Ab")
    _, out = run(env, "RR", "RR")
    assert cost(out) == [GOAL, GOAL]
    assert out["terminated"].all()


def test_formation_reward_is_minus_the_share():
    env = make_env(
        """
        ab...
        .....
        .AB..
        """
    )
    # p - g after the step: a (-2, -1),
    # b: (-2, 0); Delta = lower medians (-2, -1): F^a = 0, F^b = 1
    (out,) = run(env, "WR")
    assert out["agents", "reward"][0, :, 1].tolist() == [0.0, -1.0]
    assert out["formation_deviation"].tolist() == [[1.0]]


def test_truncation_at_max_steps():
    env = make_env("a..A", max_steps=2)
    out1, out2 = run(env, "W", "W")
    assert not out1["done"].any()
    assert out2["truncated"].all() and out2["done"].all() and not out2["terminated"].any()


def test_partial_reset_takes_the_next_instance():
    maps = ["aA..", ".aA.", "..aA"]
    env = MAiFEnv(instances=instances_from_maps(*maps), batch_size=[2], backend=BACKEND)
    td = env.reset()
    assert env.instance_index.tolist() == [0, 1]
    td.set(("agents", "action"), parse_actions("R", "W"))
    nxt = env.step(td)["next"]
    assert nxt["done"].tolist() == [[True], [False]]
    nxt.set("_reset", nxt["done"].clone())
    before = env.position[1].clone()
    out = env.reset(nxt)
    assert env.instance_index.tolist() == [2, 1]
    assert out["agents", "position"][:, 0].tolist() == [[0, 2], before[0].tolist()]
    assert not out["done"].any()
    # wrapping around: the next reset of env 1 takes instance 0
    nxt.set("_reset", torch.tensor([[False], [True]]))
    env.reset(nxt)
    assert env.instance_index.tolist() == [2, 0]


def test_dynamic_switch_changes_goals_rewards_and_termination():
    m = parse_map(
        """
        aA...
        .....
        """
    )
    inst = instances_from_maps("aA...\n.....", goals_switch=torch.tensor([[[1, 4]]]), switch_step=2)
    env = MAiFEnv(instances=inst, batch_size=[1], backend=BACKEND)
    assert m["goals"].tolist() == [[0, 1]]
    out1, out2, out3, out4 = run(env, "R", "W", "R", "D")
    # on its first goal at t=1, but the switch is pending: not terminated, no +3
    assert not out1["terminated"].any() and cost(out1) == [GOAL]
    # t=2: goals switch to (1, 4); the wait is now off the goal
    assert out2["agents", "goal"][0].tolist() == [[1, 4]]
    assert cost(out2) == [MOVE] and not out2["terminated"].any()
    assert not out3["terminated"].any()
    # direction channels now point to the new goal (down-right of the agent)
    assert out3["agents", "observation"][0, 0, 3, 4, 4] == 1  # down lowers the distance
    assert out3["agents", "observation"][0, 0, 5, 4, 4] == 1  # right lowers it too
    assert out4["agents", "position"][0].tolist() == [[1, 2]]


def test_observation_channels_on_a_hand_made_map():
    env = make_env(
        """
        #....
        .a#b.
        ...A.
        """,
        fov=3,
    )
    obs = env.reset()["agents", "observation"][0, 0]  # agent a at (1, 1), goal (2, 3)
    expected = {
        0: [[0, 0, 0], [0, 0, 0], [0, 0, 0]],  # b at (1, 3) is outside a's 3x3 view
        1: [[1, 0, 0], [0, 0, 1], [0, 0, 0]],
        # distances to (2, 3) in a's view:  #  4  3 / 4  3  # / 3  2  1
        2: [[0, 0, 0], [0, 0, 0], [0, 0, 0]],  # up: never lowers
        3: [[0, 1, 0], [1, 1, 0], [0, 0, 0]],
        4: [[0, 0, 0], [0, 0, 0], [0, 0, 0]],
        5: [[0, 1, 1], [1, 0, 0], [1, 1, 1]],
    }
    for ch, grid in expected.items():
        assert obs[ch].tolist() == grid, f"channel {ch}"
    obs_b = env.reset()["agents", "observation"][0, 1]  # b at (1, 3)
    assert obs_b[0].sum() == 0
    assert obs_b[1].tolist() == [[0, 0, 0], [1, 0, 0], [0, 0, 0]]


def test_other_agent_channel_and_outside_is_obstacle():
    env = make_env(
        """
        ab.
        ...
        """,
        fov=5,
    )
    obs = env.reset()["agents", "observation"][0]
    # a at (0, 0): its 5x5 view is centred on (2, 2)
    assert obs[0, 0].tolist()[2] == [0, 0, 0, 1, 0]
    assert obs[0, 0, 2, 2] == 0  # own cell is 0
    assert obs[0, 1, :2].sum() == 10  # two rows above the map are obstacle
    assert obs[0, 1, :, :2].sum() == 10  # two columns left of the map are obstacle
    assert obs[0, 1, 2:4, 2:5].sum() == 0  # the map itself is free


def test_relative_position_and_mean_action():
    env = make_env(
        """
        a.b......c
        .A.B.....C
        """,
        fov=3,
    )
    td = env.reset()
    rel = td["agents", "relative_position"][0]
    assert rel[0, 1].tolist() == [0.0, 2.0, 0.0, 2.0]
    assert rel[1, 0].tolist() == [0.0, -2.0, 0.0, -2.0]
    assert rel[0, 0].tolist() == [0.0] * 4
    assert td["agents", "mean_action"].abs().sum() == 0  # zeros at reset
    (out,) = run(env, "RLW")  # a -> (0, 1), b -> (0, 1)? tie: a wins, b stays at (0, 2)
    ma = out["agents", "mean_action"][0]
    # a at (0,1) sees b (0,2): b's action was L; b sees a: R; c has no neighbour
    assert ma[0].tolist() == [0.0, 0.0, 1.0, 0.0, 0.0]
    assert ma[1].tolist() == [0.0, 0.0, 0.0, 1.0, 0.0]
    assert ma[2].tolist() == [0.0] * 5


def test_mean_action_averages_neighbours():
    env = make_env("abc", fov=5)
    (out,) = run(env, "WWR")  # c bumps the border
    ma = out["agents", "mean_action"][0]
    assert ma[0].tolist() == [0.0, 0.0, 0.0, 0.5, 0.5]


@pytest.mark.parametrize("device", ["cpu"] + (["cuda"] if torch.cuda.is_available() else []))
def test_device(device, backend):
    if device != "cpu" and backend == "numba":
        pytest.skip("the numba backend is CPU only")
    env = make_env("ab..\n...B\n..A.", device=device)
    assert env._numba == (backend == "numba")
    (out,) = run(env, "DR")
    assert out["agents", "position"].device.type == device
