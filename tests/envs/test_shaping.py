"""``goal_distance`` and the path shaping transforms, on string maps.

``ShortestPathShaping`` is ``kappa * (d_t - gamma * d_{t+1})`` with ``d_{t+1} = 0`` on the
terminating step (DESIGN §1); ``ProgressBonus`` is the older undiscounted bonus.
"""

from __future__ import annotations

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from maif.envs import (
    InstanceGenerator,
    MAiFEnv,
    ProgressBonus,
    ShortestPathShaping,
    instances_from_maps,
    parse_actions,
)

MOVE, HIT, GOAL = -0.075, -0.5, 3.0
KAPPA, GAMMA = 0.5, 0.9


@pytest.fixture(params=["torch", "numba"])
def backend(request):
    return request.param


def play(env, *steps: str):
    """Reset, play scripted steps; returns the reset td and the list of "next" tds."""
    td = env.reset()
    first = td.clone()
    outs = []
    for moves in steps:
        td.set(("agents", "action"), parse_actions(moves))
        td = env.step(td)
        outs.append(td["next"].clone())
        td = td["next"].clone()
    return first, outs


def dist(td) -> list[float]:
    return td["agents", "goal_distance"][0, :, 0].tolist()


def cost(td) -> list[float]:
    return [round(v, 4) for v in td["agents", "reward"][0, :, 0].tolist()]


# ----------------------------------------------------------------------------- goal_distance


def test_goal_distance_is_the_bfs_distance(backend):
    # b's way to B goes over the top (4 cells); after its step down it is 5 (either way round)
    env = MAiFEnv(
        instances=instances_from_maps(
            """
            a..A
            .B#b
            ..#.
            ....
            """
        ),
        batch_size=[1],
        backend=backend,
    )
    first, (s1, s2) = play(env, "RD", "RL")
    assert dist(first) == [3.0, 4.0]
    assert dist(s1) == [2.0, 5.0]
    assert dist(s2) == [1.0, 5.0]  # b's move left bumps into the wall
    assert first["agents", "goal_distance"].dtype == torch.float32
    assert first["agents", "goal_distance"].shape == (1, 2, 1)
    check_env_specs(env)


def test_goal_distance_follows_the_formation_switch(backend):
    inst = instances_from_maps(
        "a...A",
        goals_switch=torch.tensor([[[0, 0]]]),
        switch_step=torch.tensor([2]),
    )
    env = MAiFEnv(instances=inst, batch_size=[1], backend=backend)
    first, outs = play(env, "R", "R", "L")
    assert dist(first) == [4.0]
    assert [dist(o) for o in outs] == [[3.0], [2.0], [1.0]]  # the goal is (0, 0) from t = 2
    check_env_specs(env)


# ----------------------------------------------------------------------------- golden shaping


def shaped_env(grid: str, backend: str = "torch", **kwargs) -> TransformedEnv:
    env = MAiFEnv(instances=instances_from_maps(grid), batch_size=[1], backend=backend, **kwargs)
    return TransformedEnv(env, ShortestPathShaping(KAPPA, gamma=GAMMA))


def test_potential_shaping_golden(backend):
    # a: d = 2 -> 1 -> 0; b: around the wall d = 2 -> 1 -> 0 (down, then left)
    grid = """
        a.A.
        .#b.
        .B..
    """
    _, outs = play(shaped_env(grid, backend), "RD", "RL")
    toward = round(MOVE + KAPPA * (2 - GAMMA * 1), 4)  # 0.475
    # the last step terminates: d_{t+1} = 0, and both get the arrival reward
    assert [cost(o) for o in outs] == [[toward, toward], [GOAL + KAPPA, GOAL + KAPPA]]
    _, outs = play(shaped_env(grid, backend), "WW", "LU")
    wait = round(MOVE + KAPPA * (2 - GAMMA * 2), 4)  # waiting off the goal still costs gamma
    assert cost(outs[0]) == [wait, wait]
    # a bumps into the border (stays at d = 2); b steps up onto a cell with d = 3
    assert cost(outs[1]) == [
        round(HIT + KAPPA * (2 - GAMMA * 2), 4),
        round(MOVE + KAPPA * (2 - GAMMA * 3), 4),
    ]


def test_formation_objective_and_truncation():
    grid = "a..A"
    shaped = shaped_env(grid, max_steps=1)
    plain = MAiFEnv(instances=instances_from_maps(grid), batch_size=[1], max_steps=1)
    (_, (s,)), (_, (p,)) = play(shaped, "R"), play(plain, "R")
    assert bool(s["truncated"]) and not bool(s["terminated"])
    # truncation is not termination: d_{t+1} = 2 is kept (the learner bootstraps there)
    assert cost(s) == [round(MOVE + KAPPA * (3 - GAMMA * 2), 4)]
    torch.testing.assert_close(s["agents", "reward"][..., 1], p["agents", "reward"][..., 1])
    check_env_specs(shaped)


def test_bad_arguments_and_gamma_check():
    with pytest.raises(ValueError, match="kappa"):
        ShortestPathShaping(-0.1, gamma=0.9)
    with pytest.raises(ValueError, match="gamma"):
        ShortestPathShaping(0.1, gamma=0.0)
    with pytest.raises(ValueError, match=r"gamma=0\.9 but the learner discounts with gamma=0\.95"):
        ShortestPathShaping(0.1, gamma=0.9).check_gamma(0.95)
    ShortestPathShaping(0.1, gamma=0.9).check_gamma(0.9)


# ----------------------------------------------------------------------------- telescoping


@settings(max_examples=12, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    kappa=st.floats(0.01, 2.0),
    gamma=st.floats(0.5, 1.0),
    dynamic=st.booleans(),
    max_steps=st.integers(1, 24),
)
def test_shaped_return_telescopes(seed, kappa, gamma, dynamic, max_steps):
    """sum_t gamma^t (c'_t - c_t) = kappa * (d_0 - gamma^T d_T) per agent, d_T = 0 if terminated."""
    gen = InstanceGenerator(8, 2, 3, density=0.1, seed=seed, dynamic=dynamic, switch_step=3)
    inst = gen.sample(1)
    plain = MAiFEnv(instances=inst, batch_size=[1], max_steps=max_steps)
    shaped = TransformedEnv(
        MAiFEnv(instances=inst, batch_size=[1], max_steps=max_steps),
        ShortestPathShaping(kappa, gamma=gamma),
    )
    rng = torch.Generator().manual_seed(seed)
    tp, ts = plain.reset(), shaped.reset()
    d0 = ts["agents", "goal_distance"][0, :, 0].double()
    diff = torch.zeros(3, dtype=torch.float64)
    t = 0
    while True:
        action = torch.nn.functional.one_hot(torch.randint(5, (1, 3), generator=rng), 5)
        tp.set(("agents", "action"), action)
        ts.set(("agents", "action"), action)
        tp, ts = plain.step(tp)["next"], shaped.step(ts)["next"]
        shaped_c = ts["agents", "reward"][0, :, 0].double()
        plain_c = tp["agents", "reward"][0, :, 0].double()
        diff += gamma**t * (shaped_c - plain_c)
        t += 1
        if bool(ts["done"]):
            break
    d_T = ts["agents", "goal_distance"][0, :, 0].double()
    if bool(ts["terminated"]):
        assert bool((d_T == 0).all())
        d_T = torch.zeros_like(d_T)
    torch.testing.assert_close(diff, kappa * (d0 - gamma**t * d_T), atol=1e-4, rtol=1e-5)


# ----------------------------------------------------------------------------- ProgressBonus

TOWARD, AWAY = round(MOVE + 0.05, 4), round(MOVE - 0.05, 4)


def progress_costs(grid: str, *steps: str) -> list[list[float]]:
    env = TransformedEnv(
        MAiFEnv(instances=instances_from_maps(grid), batch_size=[1]), ProgressBonus(0.05)
    )
    return [cost(o) for o in play(env, *steps)[1]]


def test_progress_bonus_toward_away_wait_and_bump():
    grid = """
        a.A.
        .#b.
        .B..
    """
    assert progress_costs(grid, "RD") == [[TOWARD, TOWARD]]
    assert progress_costs(grid, "LW") == [[HIT, MOVE]]
    assert progress_costs(grid, "DU") == [[AWAY, AWAY]]
    assert progress_costs(grid, "WL") == [[MOVE, HIT]]
    with pytest.raises(ValueError, match="kappa"):
        ProgressBonus(-0.1)


# ----------------------------------------------------------------------------- in the trainer


def test_trainer_builds_shaping_with_the_loss_gamma_and_rejects_another(tmp_path):
    from maif.trainers import MFCEQTrainer, builders, load_config

    cfg = load_config(
        [
            "experiment=smoke",
            f"out_dir={tmp_path}",
            "progress=false",
            "env.shaping=0.2",
            "loss.gamma=0.9",
            "collector.total_frames=64",
            "eval.every=0",
        ]
    )
    trainer = MFCEQTrainer(cfg)
    collector = trainer._default_collector(trainer.policy, 12, 3, 0, 64)
    (shaping,) = [t for t in collector.env.transform if isinstance(t, ShortestPathShaping)]
    assert shaping.gamma == pytest.approx(0.9) and shaping.kappa == 0.2
    collector.shutdown()
    with pytest.raises(ValueError, match="needs the learner's gamma"):
        builders.make_env(cfg.env, 12, 3, seed=0)

    def other_gamma(policy, map_size, num_agents, seed, total_frames):
        return builders.make_collector(
            cfg.env, cfg.collector, policy, map_size, num_agents, seed, total_frames, gamma=0.5
        )

    trainer = MFCEQTrainer(cfg, collector_factory=other_gamma)
    with pytest.raises(ValueError, match=r"gamma=0\.5 but the learner discounts with gamma=0\.9"):
        trainer.train()
