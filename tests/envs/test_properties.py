"""Property tests of the dynamics and the formation deviation (hypothesis)."""

from __future__ import annotations

import itertools

import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from maif.envs.dynamics import ACTION_DELTAS, resolve_moves
from maif.metrics import formation_deviation, formation_shares


@st.composite
def boards(draw, max_side: int = 6, max_agents: int = 6):
    H = draw(st.integers(2, max_side))
    W = draw(st.integers(2, max_side))
    cells = H * W
    M = draw(st.integers(1, min(max_agents, cells - 1)))
    n_obst = draw(st.integers(0, cells - M))
    perm = draw(st.permutations(range(cells)))
    grid = torch.zeros(H * W, dtype=torch.bool)
    grid[list(perm[M : M + n_obst])] = True
    pos = torch.tensor([[p // W, p % W] for p in perm[:M]], dtype=torch.int64)
    actions = torch.tensor(draw(st.lists(st.integers(0, 4), min_size=M, max_size=M)))
    return grid.view(H, W), pos, actions


@settings(max_examples=300, deadline=None)
@given(boards())
def test_step_invariants(board):
    grid, pos, act = board
    new, collided = resolve_moves(grid[None], pos[None], act[None])
    new, collided = new[0], collided[0]
    H, W = grid.shape
    # no two agents share a cell
    assert len({tuple(p) for p in new.tolist()}) == len(new)
    # each move is at most one cell, onto a free cell on the map
    assert ((new - pos).abs().sum(-1) <= 1).all()
    assert ((new >= 0).all(-1) & (new[:, 0] < H) & (new[:, 1] < W)).all()
    assert not grid[new[:, 0], new[:, 1]].any()
    # no swaps
    for i, j in itertools.combinations(range(len(pos)), 2):
        assert not (
            (new[i] == pos[j]).all() and (new[j] == pos[i]).all() and (new[i] != pos[i]).any()
        )
    # an agent either makes its move or stays; it stays collided iff it wanted to move
    wanted = pos + ACTION_DELTAS[act]
    moved = (new != pos).any(-1)
    assert (new[moved] == wanted[moved]).all()
    assert (collided == (~moved & (act != 4))).all()


@settings(max_examples=200, deadline=None)
@given(boards(max_side=5, max_agents=4))
def test_batched_equals_one_by_one(board):
    grid, pos, act = board
    new1, col1 = resolve_moves(grid[None], pos[None], act[None])
    # a batch of two copies gives the single answer twice (no cross-talk between envs)
    batch_grid = torch.stack([grid, grid])
    new2, col2 = resolve_moves(batch_grid, torch.stack([pos, pos]), torch.stack([act, act]))
    assert (new2 == new1).all() and (col2 == col1).all()


coords = st.lists(st.tuples(st.integers(-6, 6), st.integers(-6, 6)), min_size=1, max_size=5)


@settings(max_examples=200, deadline=None)
@given(coords, st.data())
def test_deviation_properties(p, data):
    M = len(p)
    cell = st.tuples(st.integers(-6, 6), st.integers(-6, 6))
    g = data.draw(st.lists(cell, min_size=M, max_size=M))
    p_t, g_t = torch.tensor(p), torch.tensor(g)
    F = float(formation_deviation(p_t, g_t))
    assert F >= 0
    shift = torch.tensor(data.draw(st.tuples(st.integers(-9, 9), st.integers(-9, 9))))
    assert float(formation_deviation(p_t + shift, g_t)) == F
    assert float(formation_deviation(p_t, g_t + shift)) == F
    # equal to the brute-force minimum over integer offsets
    best = min(
        int((p_t - g_t - torch.tensor([dx, dy])).abs().sum())
        for dx in range(-13, 14)
        for dy in range(-13, 14)
    )
    assert F == best
    assert formation_shares(p_t, g_t).shape == (M,)


@settings(max_examples=25, deadline=None)
@given(
    st.integers(8, 14),
    st.integers(2, 3),
    st.integers(1, 9),
    st.integers(1, 4),
    st.booleans(),
    st.integers(0, 10_000),
    st.booleans(),
)
def test_numba_and_torch_backends_give_identical_episodes(L, f, M, B, dynamic, seed, categorical):
    """Identical episodes, one-hot or index actions alike (invalid actions:
    ``tests/reliability/test_env_actions.py``)."""
    from maif.envs import InstanceGenerator, MAiFEnv

    M = min(M, f * f)

    def env(backend):
        gen = InstanceGenerator(L, f, M, density=0.2, dynamic=dynamic, switch_step=3, seed=seed)
        return MAiFEnv(
            generator=gen,
            batch_size=[B],
            max_steps=12,
            backend=backend,
            fov=5,
            categorical_actions=categorical,
        )

    e1, e2 = env("torch"), env("numba")
    t1, t2 = e1.reset(), e2.reset()
    assert (t1 == t2).all()
    g = torch.Generator().manual_seed(seed)
    for _ in range(20):
        a = torch.randint(0, 5, (B, M), generator=g)
        if not categorical:
            a = torch.nn.functional.one_hot(a, 5)
        t1.set(("agents", "action"), a)
        t2.set(("agents", "action"), a.clone())
        (s1, t1), (s2, t2) = e1.step_and_maybe_reset(t1), e2.step_and_maybe_reset(t2)
        assert (s1 == s2).all()
