"""The CS-PIBT collision shield: golden string maps, properties, and shielded rollouts.

Maps as in POGEMA (``.`` free, ``#`` obstacle, ``a``.. agents, ``A``.. goals); preferences are
written per agent as the five action letters ``U D L R W`` in preference order, expected
actions as one letter per agent.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from tensordict.nn import TensorDictModule

from maif.envs import InstanceGenerator, instances_from_maps, parse_map, render_map
from maif.envs._numba_step import resolve_kernel
from maif.envs.bfs import distance_maps
from maif.envs.dynamics import ACTION_DELTAS, resolve_moves
from maif.envs.grid import ACTION_LETTERS
from maif.evaluation.solvers import make_solver
from maif.solvers import Instance, validate_solution
from maif.solvers.learned import MFCEQSolver, load_policy_network
from maif.solvers.rollout import policy_rollout
from maif.solvers.shield import cs_pibt, preference_order, update_priorities


def scores_of(*prefs: str) -> torch.Tensor:
    """``[1, M, 5]`` scores from one ranking string per agent (first letter: score 4)."""
    s = torch.zeros(1, len(prefs), 5, dtype=torch.float64)
    for i, p in enumerate(prefs):
        assert sorted(p) == sorted(ACTION_LETTERS), p
        for rank, ch in enumerate(p):
            s[0, i, ACTION_LETTERS.index(ch)] = 4 - rank
    return s


def shield(text: str, *prefs: str, priorities=None, numba: bool = True) -> str:
    m = parse_map(text)
    M = m["starts"].shape[0]
    prio = torch.zeros(1, M) if priorities is None else torch.tensor([priorities], dtype=float)
    act = cs_pibt(m["grid"][None], m["starts"][None], scores_of(*prefs), prio, use_numba=numba)
    return "".join(ACTION_LETTERS[a] for a in act[0].tolist())


CORRIDOR = """
    ######
    .ab...
    ######
"""


@pytest.mark.parametrize("numba", [True, False])
def test_corridor_head_on_the_higher_priority_agent_pushes_the_other_back(numba):
    # a wants right, b wants left (into each other); U/D are walls
    assert shield(CORRIDOR, "RWLUD", "LWRUD", priorities=[1, 0], numba=numba) == "RR"
    # with b first, b pushes a back to the left
    assert shield(CORRIDOR, "RWLUD", "LWRUD", priorities=[0, 1], numba=numba) == "LL"
    # equal priorities: the lower index (a) plans first
    assert shield(CORRIDOR, "RWLUD", "LWRUD", numba=numba) == "RR"


@pytest.mark.parametrize("numba", [True, False])
def test_swap_attempt_in_the_open_is_resolved_by_a_side_step(numba):
    text = """
        ....
        .ab.
        ....
    """
    # a takes b's cell; b may not swap into a's cell nor stay (a reserved it): it steps down
    assert shield(text, "RWLUD", "LWDUR", priorities=[1, 0], numba=numba) == "RD"


@pytest.mark.parametrize("numba", [True, False])
def test_chain_of_pushes(numba):
    text = """
        #####
        abc..
        #####
    """
    # b and c would rather wait, but a pushes b, which pushes c
    assert shield(text, "RWLUD", "WLRUD", "WLRUD", priorities=[2, 0, 0], numba=numba) == "RRR"


@pytest.mark.parametrize("numba", [True, False])
def test_blocked_chain_backtracks_to_the_next_action(numba):
    text = """
        #####
        .abc#
        #####
    """
    # c cannot leave (wall right, b left), so b cannot, so a takes its next action
    assert shield(text, "RWLUD", "RWLUD", "RWLUD", priorities=[2, 1, 0], numba=numba) == "WWW"
    assert shield(text, "RLWUD", "RWLUD", "RWLUD", priorities=[2, 1, 0], numba=numba) == "LWW"


@pytest.mark.parametrize("numba", [True, False])
def test_action_into_a_wall_or_off_the_map_is_replaced(numba):
    assert shield("a#.", "RWLUD", numba=numba) == "W"
    assert shield("a#.", "RULDW", numba=numba) == "W"  # U, L: off the map, D: no row
    text = """
        a.
        ..
    """
    assert shield(text, "ULRDW", numba=numba) == "R"


@pytest.mark.parametrize("numba", [True, False])
def test_rotation_of_four_and_following_are_kept(numba):
    text = """
        ab
        dc
    """
    # a clockwise cycle of four (legal under DESIGN §1): unchanged
    assert shield(text, "RWLUD", "DWLUR", "LWRUD", "UWLRD", numba=numba) == "RDLU"
    # following into a vacated cell: a follows b to the right
    assert shield("ab.", "RWLUD", "RWLUD", numba=numba) == "RR"


def _distance_scores(grid, pos, goals):
    """A shortest-path policy's scores: minus the BFS distance to the goal after each action
    (-1000 off the map or into an obstacle); ties in action order (U, D, L, R, W)."""
    dist = distance_maps(grid[None], goals[None])[0]  # [M, H, W]
    H, W = grid.shape
    M = pos.shape[0]
    s = torch.full((1, M, 5), -1000.0, dtype=torch.float64)
    for i in range(M):
        for a in range(5):
            r, c = (pos[i] + ACTION_DELTAS[a]).tolist()
            if 0 <= r < H and 0 <= c < W and not grid[r, c]:
                s[0, i, a] = -float(dist[i, r, c])
    return s


def test_agent_on_its_goal_is_pushed_away_and_returns():
    m = parse_map(
        """
        ##.##
        a.b.A
        """
    )  # b sits on its goal (no B); a must pass through it
    grid, pos, goals = m["grid"], m["starts"][None], m["goals"][None]
    prio = torch.zeros(1, 2, dtype=torch.float64)
    boards, actions = [], []
    for _ in range(4):
        act = cs_pibt(grid[None], pos, _distance_scores(grid, pos[0], goals[0]), prio)
        pos, collided = resolve_moves(grid[None], pos, act)
        assert not collided.any()
        prio = update_priorities(prio, pos, goals)
        actions.append("".join(ACTION_LETTERS[a] for a in act[0].tolist()))
        boards.append(render_map(grid, pos[0]))
    # b (priority 0 on its goal) is pushed up by a (priority 1), then comes back behind a
    assert actions == ["RW", "RU", "RD", "RW"]
    assert boards == [
        "##.##\n.ab..",
        "##b##\n..a..",
        "##.##\n..ba.",
        "##.##\n..b.a",
    ]


def test_preference_order_puts_the_sampled_action_first():
    s = torch.tensor([[[0.2, 0.1, 0.3, 0.3, 0.1]]])
    assert preference_order(s).tolist() == [[[2, 3, 0, 1, 4]]]  # ties: lower index first
    assert preference_order(s, torch.tensor([[4]])).tolist() == [[[4, 2, 3, 0, 1]]]
    assert preference_order(s, torch.tensor([[2]])).tolist() == [[[2, 3, 0, 1, 4]]]


def test_update_priorities_grows_off_the_goal_and_resets_on_it():
    goals = torch.tensor([[[0, 0], [1, 1], [2, 2]]])
    pos = torch.tensor([[[0, 0], [1, 0], [2, 2]]])
    prio = torch.tensor([[3.0, 3.0, 0.0]])
    assert update_priorities(prio, pos, goals).tolist() == [[0.0, 4.0, 0.0]]
    assert prio.tolist() == [[3.0, 3.0, 0.0]]  # not modified


# ------------------------------------------------------------------------------ properties


@st.composite
def shield_inputs(draw, max_side: int = 5, max_agents: int = 6):
    H = draw(st.integers(1, max_side))
    W = draw(st.integers(2, max_side))
    cells = H * W
    M = draw(st.integers(1, min(max_agents, cells)))
    n_obst = draw(st.integers(0, cells - M))
    perm = draw(st.permutations(range(cells)))
    grid = torch.zeros(H * W, dtype=torch.bool)
    grid[list(perm[M : M + n_obst])] = True
    pos = torch.tensor([[p // W, p % W] for p in perm[:M]], dtype=torch.int64)
    values = st.floats(-3, 3, allow_nan=False, width=32)
    rows = st.lists(st.lists(values, min_size=5, max_size=5), min_size=M, max_size=M)
    scores = torch.tensor(draw(rows))
    prio = torch.tensor(draw(st.lists(st.integers(0, 3), min_size=M, max_size=M)), dtype=float)
    first = torch.tensor(draw(st.lists(st.integers(0, 4), min_size=M, max_size=M)))
    use_first = draw(st.booleans())
    return grid.view(H, W), pos, scores, prio, first if use_first else None


def _step_both_backends(grid, pos, act):
    new, collided = resolve_moves(grid[None], pos[None], act[None])
    new_nb = np.empty((1, *pos.shape), dtype=np.int64)
    col_nb = np.empty((1, pos.shape[0]), dtype=np.bool_)
    resolve_kernel(grid[None].numpy(), pos[None].numpy(), act[None].numpy(), new_nb, col_nb)
    assert (torch.from_numpy(new_nb) == new).all() and (torch.from_numpy(col_nb) == collided).all()
    return new[0], collided[0]


@settings(max_examples=300, deadline=None)
@given(shield_inputs())
def test_shielded_actions_never_collide(inputs):
    grid, pos, scores, prio, first = inputs
    saved = [x.clone() for x in (grid, pos, scores, prio)]
    act = cs_pibt(
        grid[None], pos[None], scores[None], prio[None], None if first is None else first[None]
    )
    for x, y in zip(saved, (grid, pos, scores, prio), strict=True):
        assert torch.equal(x, y)  # inputs untouched
    new, collided = _step_both_backends(grid, pos, act[0])
    assert not collided.any()
    # every agent reached the cell its action points to
    assert (new == pos + ACTION_DELTAS[act[0]]).all()
    # the compiled kernel and the same code in Python agree
    f = None if first is None else first[None]
    py = cs_pibt(grid[None], pos[None], scores[None], prio[None], f, use_numba=False)
    assert torch.equal(act, py)


@settings(max_examples=300, deadline=None)
@given(shield_inputs())
def test_collision_free_first_choices_are_kept(inputs):
    """PIBT changes nothing when every agent's first choice already collides nobody: each
    agent, in priority order, finds its first choice unreserved and swap-free."""
    grid, pos, scores, prio, first = inputs
    top = preference_order(scores[None], None if first is None else first[None])[0, :, 0]
    _, collided = resolve_moves(grid[None], pos[None], top[None])
    act = cs_pibt(
        grid[None], pos[None], scores[None], prio[None], None if first is None else first[None]
    )
    if not collided.any():
        assert torch.equal(act[0], top)


@settings(max_examples=200, deadline=None)
@given(shield_inputs(max_agents=1))
def test_a_single_agent_gets_its_best_valid_action(inputs):
    grid, pos, scores, prio, first = inputs
    H, W = grid.shape
    order = preference_order(scores[None], None if first is None else first[None])[0, 0]
    valid = []
    for a in order.tolist():
        r, c = (pos[0] + ACTION_DELTAS[a]).tolist()
        if 0 <= r < H and 0 <= c < W and not grid[r, c]:
            valid.append(a)
    act = cs_pibt(
        grid[None], pos[None], scores[None], prio[None], None if first is None else first[None]
    )
    assert act.tolist() == [[valid[0]]]  # wait is always valid, so valid is never empty


# ------------------------------------------------------------------------------ bad input


def test_bad_input_is_a_clear_error():
    m = parse_map("a.b")
    grid, pos = m["grid"][None], m["starts"][None]
    s, p = torch.zeros(1, 2, 5), torch.zeros(1, 2)
    with pytest.raises(ValueError, match="grid must be a .B, H, W. bool"):
        cs_pibt(grid.int(), pos, s, p)
    with pytest.raises(ValueError, match="positions must be"):
        cs_pibt(grid, pos.float(), s, p)
    with pytest.raises(ValueError, match=r"scores must be \[1, 2, 5\]"):
        cs_pibt(grid, pos, torch.zeros(1, 3, 5), p)
    with pytest.raises(ValueError, match="NaN or inf"):
        cs_pibt(grid, pos, torch.full((1, 2, 5), float("nan")), p)
    with pytest.raises(ValueError, match="priorities must be"):
        cs_pibt(grid, pos, s, torch.zeros(2))
    with pytest.raises(ValueError, match="first must hold actions in 0..4"):
        cs_pibt(grid, pos, s, p, first=torch.tensor([[0, 5]]))
    with pytest.raises(ValueError, match="off the 1 x 3 map"):
        cs_pibt(grid, torch.tensor([[[0, 0], [0, 3]]]), s, p)
    with pytest.raises(ValueError, match="on an obstacle"):
        cs_pibt(parse_map("a#b")["grid"][None], torch.tensor([[[0, 0], [0, 1]]]), s, p)
    with pytest.raises(ValueError, match="share the cell"):
        cs_pibt(grid, torch.tensor([[[0, 0], [0, 0]]]), s, p)
    net, _ = load_policy_network(MFCEQSolver().checkpoint)
    insts = instances_from_maps("a.A")
    with pytest.raises(ValueError, match="shield must be null"):
        policy_rollout(net, insts, max_steps=2, shield="cbs")
    with pytest.raises(ValueError, match="solver.shield must be null"):
        make_solver("mfceq", shield="naive")


# ------------------------------------------------------------------------------ rollouts


class ConstantQ(torch.nn.Module):
    """A stand-in Q-network: the same vector Q-values for every agent (both objectives)."""

    def __init__(self, q: list[float]) -> None:
        super().__init__()
        self.register_buffer("q", torch.tensor(q))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.q.expand(*obs.shape[:2], 5)[..., None].expand(-1, -1, -1, 2).clone()


def test_rollout_counts_collisions_and_the_shield_removes_them():
    # the agent always prefers up (off the map), then right, down, left, wait
    net = TensorDictModule(
        ConstantQ([5.0, 3.0, 2.0, 4.0, 0.0]),
        in_keys=[("agents", "observation")],
        out_keys=[("agents", "action_value")],
    )
    insts = instances_from_maps(
        """
        a.
        .A
        """
    )
    pure = policy_rollout(net, insts, max_steps=5)
    assert pure["collisions"].tolist() == [5] and pure["success"].tolist() == [False]
    shielded = policy_rollout(net, insts, max_steps=5, shield="pibt")
    # up is replaced by right, then (up and right off the map) by down, onto the goal
    assert shielded["collisions"].tolist() == [0] and shielded["makespan"].tolist() == [2]
    assert shielded["paths"][0, 0].tolist() == [[0, 0], [0, 1], [1, 1]]


def _reference_paths(net, inst, lam: float, beta: float | None, seed: int) -> torch.Tensor:
    """The pure policy's positions by TorchRL's own ``env.rollout`` (one instance)."""
    from torchrl.envs import Compose, ExplorationType, TransformedEnv, set_exploration_type

    from maif.envs import MAiFEnv, PreferenceTransform, StillCounter
    from maif.modules import make_mfq_policy

    exploration = "greedy" if beta is None else "boltzmann"
    policy = make_mfq_policy(net, exploration=exploration, beta_init=beta or 1.0)
    # the stall counters too: the shipped network reads them (model.still_steps = 8)
    transforms = Compose(PreferenceTransform(lam=lam), StillCounter())
    env = TransformedEnv(MAiFEnv(instances=inst, batch_size=[1]), transforms)
    mode = ExplorationType.DETERMINISTIC if beta is None else ExplorationType.RANDOM
    with torch.random.fork_rng(devices=[]), set_exploration_type(mode), torch.no_grad():
        torch.manual_seed(seed)
        roll = env.rollout(64, policy, break_when_any_done=True)
    steps = roll["next", "agents", "position"][0]  # [T, M, 2]
    return torch.cat([roll["agents", "position"][0, :1], steps]).transpose(0, 1)


@pytest.mark.parametrize("beta", [None, 50.0])
def test_default_rollout_is_the_pure_policy_bit_for_bit(beta):
    net, _ = load_policy_network(MFCEQSolver().checkpoint)
    insts = InstanceGenerator(12, 3, 3, seed=7).sample(3)
    for i in range(3):
        one = insts[i : i + 1]
        out = policy_rollout(net, one, lam=0.8, max_steps=64, beta=beta, seed=5)
        ref = _reference_paths(net, one, 0.8, beta, 5)
        assert torch.equal(out["paths"][0], ref)


@pytest.mark.slow
def test_shielded_shipped_model_never_collides():
    net, fov = load_policy_network(MFCEQSolver().checkpoint)
    insts = InstanceGenerator(16, 4, 8, seed=11).sample(4)
    for beta in (None, 50.0):
        out = policy_rollout(net, insts, lam=0.8, fov=fov, max_steps=96, beta=beta, shield="pibt")
        assert out["collisions"].tolist() == [0, 0, 0, 0]
    plans = MFCEQSolver(preference=0.8, max_steps=96, shield="pibt").solve_set(insts)
    for i, plan in enumerate(plans):
        if plan.success:
            validate_solution(Instance.from_tensordict(insts, i), plan.paths)


def test_maif_evaluate_solver_shield_pibt(tmp_path):
    from maif.data import load_solutions, save_instances
    from maif.evaluation.cli import evaluate_main

    save_instances(InstanceGenerator(12, 3, 3, seed=2).sample(2), tmp_path / "inst")
    common = [f"instances={tmp_path / 'inst'}", "progress=false", "solver.max_steps=48"]
    for shield, out in (("pibt", "shielded"), ("null", "pure")):
        argv = ["solver=mfceq", f"solver.shield={shield}", f"out={tmp_path / out}", *common]
        assert evaluate_main(argv) == 0
    shielded, _, summary = load_solutions(tmp_path / "shielded")
    assert summary["num_instances"] == 2 and shielded["paths"].shape[:2] == (2, 3)
    with pytest.raises(ValueError, match="solver.shield must be null"):
        evaluate_main(["solver=mfceq", "solver.shield=true", f"out={tmp_path / 'x'}", *common])
