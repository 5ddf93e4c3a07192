"""``StillCounter``: the steps each agent has stayed in its cell, as a TorchRL transform."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from maif.envs import (
    InstanceGenerator,
    MAiFEnv,
    PreferenceTransform,
    StillCounter,
    instances_from_maps,
    parse_actions,
)

STILL = ("agents", "still")


def make_env(*maps: str) -> TransformedEnv:
    env = MAiFEnv(instances=instances_from_maps(*maps), batch_size=[len(maps)])
    return TransformedEnv(env, StillCounter())


def play(env, *steps: tuple[str, ...]) -> list[list[list[int]]]:
    """Reset, then the scripted steps; each step's counts ``[B][M]``."""
    td = env.reset()
    assert td[STILL].eq(0).all() and td[STILL].shape == (*td["agents"].batch_size, 1)
    counts = []
    for moves in steps:
        td.set(("agents", "action"), parse_actions(*moves))
        td = env.step(td)["next"].clone()
        counts.append(td[STILL].squeeze(-1).tolist())
    return counts


def test_golden_moves_waits_bumps_and_collisions():
    # a moves right twice then waits; b bumps the wall, then a and b both aim at (1, 1)
    env = make_env(
        """
        a..A
        .#..
        b.B.
        """
    )
    # 1: a R (moves), b L (off the map: stays); 2: a R (moves), b U (moves to (1, 0));
    # 3: a W (waits), b R (into '#': stays); 4: a W (waits), b U (moves to (0, 0))
    counts = play(env, ("RL",), ("RU",), ("WR",), ("WU",))
    assert counts == [[[0, 1]], [[0, 0]], [[1, 1]], [[2, 0]]]


def test_a_collision_counts_as_staying():
    env = make_env(
        """
        a.b
        A.B
        """
    )
    # both aim at (0, 1): a (the lower index) takes it, b is sent back and counts (DESIGN §1)
    assert play(env, ("RL",), ("WW",), ("DD",)) == [[[0, 1]], [[1, 2]], [[0, 0]]]


def test_batches_count_apart():
    env = make_env("a..A", "aA..")
    assert play(env, ("R", "W"), ("R", "W")) == [[[0], [1]], [[0], [2]]]


def test_a_partial_reset_zeroes_only_the_reset_envs():
    env = make_env("a.A", "a.A")
    td = env.reset()
    for _ in range(3):
        td.set(("agents", "action"), parse_actions("W", "W"))
        td = env.step(td)["next"].clone()
    assert td[STILL].squeeze(-1).tolist() == [[3], [3]]
    td.set("_reset", torch.tensor([[True], [False]]))
    out = env.reset(td)
    assert out[STILL].squeeze(-1).tolist() == [[0], [3]]


def test_specs_inputs_and_errors():
    gen = InstanceGenerator(12, 3, 3, seed=0)
    env = TransformedEnv(MAiFEnv(generator=gen, batch_size=[2]), PreferenceTransform(lam=0.5))
    env.append_transform(StillCounter())
    check_env_specs(env)
    spec = env.observation_spec[STILL]
    assert spec.dtype == torch.int64 and spec.shape == (2, 3, 1)
    td = env.reset()
    td.set(("agents", "action"), parse_actions("WWW", "WWW"))
    before = td[STILL].clone()
    env.step(td)
    assert td[STILL].equal(before)  # the step's input is left as it was
    with pytest.raises(KeyError, match="StillCounter needs .*still"):
        env.step(td.exclude(STILL))
