"""``InstancePool``: training instances drawn from a stored set, alone and in a mixture."""

from __future__ import annotations

import pytest
import torch

from maif.data import save_instances
from maif.envs import InstanceGenerator, InstanceMixture, InstancePool, MAiFEnv


def _set(n=6, M=3, L=12, seed=0):
    return InstanceGenerator(L, 3, M, seed=seed).sample(n)


def test_draws_are_seeded_copies_of_the_sets_instances(tmp_path):
    insts = _set()
    before = insts.clone()
    save_instances(insts, tmp_path / "set")
    pool = InstancePool(tmp_path / "set", seed=3)
    assert (pool.num_agents, pool.map_size, pool.max_map_size, len(pool)) == (3, 12, 12, 6)
    assert not pool.dynamic and "6 instances of 3 agents" in repr(pool)
    a = pool.sample(20)
    # every draw is one of the set's instances, and all of them are drawn in 20
    hits = [[bool((a[i] == insts[j]).all()) for j in range(6)] for i in range(20)]
    assert all(sum(row) >= 1 for row in hits)
    assert all(any(row[j] for row in hits) for j in range(6))
    pool.manual_seed(3)
    assert (pool.sample(20) == a).all()  # reseeded: the same draws
    a["starts"].zero_()  # a draw is a copy: the pool (and the caller's set) stay as they were
    assert (pool.instances == before).all() and (insts == before).all()


def test_bad_sets_and_requests_are_errors_naming_the_problem(tmp_path):
    with pytest.raises(ValueError, match="non-empty"):
        InstancePool(_set()[:0])
    bad = _set()
    bad["starts"][2, 1] = bad["starts"][2, 0]  # two agents on one cell
    with pytest.raises(ValueError, match="instance 2"):
        InstancePool(bad)
    pool = InstancePool(_set(), seed=0)
    with pytest.raises(ValueError, match="3 agents, asked for 4"):
        pool.sample(2, num_agents=4)
    with pytest.raises(ValueError, match=">= 1"):
        pool.sample(0)


def test_a_mixture_with_a_pool_plays_its_instances_in_maifenv():
    stored = _set(n=4, L=12, seed=5)
    pool = InstancePool(stored, seed=0)
    mix = InstanceMixture([InstanceGenerator(16, 3, 3), pool], weights=[0, 1], seed=0)
    assert mix.max_map_size == 16
    env = MAiFEnv(generator=mix, batch_size=[3])
    td = env.reset()
    # every env starts from one of the stored instances (its 12x12 map padded to 16x16)
    for b in range(3):
        assert any(
            torch.equal(td["agents", "position"][b], stored["starts"][j])
            and torch.equal(td["agents", "goal"][b], stored["goals"][j])
            for j in range(4)
        )
    assert env.rollout(4)["agents", "observation"].shape[:3] == (3, 4, 3)
