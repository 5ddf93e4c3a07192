"""The batched policy rollout: one function under two names, seeded Boltzmann sampling."""

from __future__ import annotations

import pytest
import torch

from maif.envs import InstanceGenerator
from maif.solvers.rollout import greedy_rollout, policy_rollout
from maif.trainers.builders import make_value_network
from maif.trainers.config import ModelConfig


def test_greedy_rollout_is_policy_rollout():
    assert greedy_rollout is policy_rollout


def test_boltzmann_rollouts_are_seeded():
    insts = InstanceGenerator(12, 3, 3, seed=5).sample(4)
    net = make_value_network(ModelConfig())
    a = policy_rollout(net, insts, max_steps=12, beta=0.5, seed=1)["paths"]
    assert torch.equal(a, policy_rollout(net, insts, max_steps=12, beta=0.5, seed=1)["paths"])
    assert not torch.equal(a, policy_rollout(net, insts, max_steps=12, beta=0.5, seed=2)["paths"])
    with pytest.raises(ValueError, match="beta"):
        policy_rollout(net, insts, max_steps=2, beta=0.0)


def test_finished_envs_sit_out_of_the_policy(monkeypatch):
    from maif.envs import MAiFEnv
    from maif.solvers.learned import PACKAGED_CHECKPOINT, load_policy_network

    net, fov = load_policy_network(PACKAGED_CHECKPOINT)
    insts = InstanceGenerator(16, 4, 4, seed=3).sample(6)
    rows, subsets = [], []
    subset = MAiFEnv.subset
    monkeypatch.setattr(MAiFEnv, "subset", lambda env, e: subsets.append(len(e)) or subset(env, e))
    hook = net.register_forward_hook(lambda m, args, out: rows.append(out.shape[0]))
    together = policy_rollout(net, insts, lam=0.8, max_steps=40, fov=fov)
    hook.remove()
    ends = together["makespan"].tolist()
    # the instances finish at different steps (an unfinished one, -1, runs all 40 steps)
    assert len({e for e in ends if e > 0}) > 1, ends
    # one network call per step, on the envs still running at that step only
    assert rows == [sum(e < 0 or e >= t for e in ends) for t in range(1, len(rows) + 1)]
    # once more than half the envs stepped have finished, the env goes on with the rest only
    assert subsets and subsets[0] < 6 and subsets == sorted(subsets, reverse=True)
    # and the same paths as each instance rolled out alone (the greedy policy is per env)
    for i in range(6):
        alone = policy_rollout(net, insts[i : i + 1], lam=0.8, max_steps=40, fov=fov)
        T = alone["paths"].shape[2]
        assert torch.equal(together["paths"][i : i + 1, :, :T], alone["paths"])
        assert together["makespan"][i] == alone["makespan"][0]
