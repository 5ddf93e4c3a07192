"""MAiFEnv follows the conventions of TorchRL's multi-agent wrappers (VMAS, PettingZoo):
group metadata, categorical actions, the group's done / terminated / truncated, and returned
tensors that belong to the caller (issue 13, items 1-4)."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDictBase
from torchrl.envs.utils import MarlGroupMapType, check_env_specs, check_marl_grouping

from maif.envs import InstanceGenerator, MAiFEnv

BACKENDS = ["torch", "numba"]


def env_of(backend="torch", B=3, M=4, dynamic=False, **kw):
    gen = InstanceGenerator(10, 3, M, density=0.1, dynamic=dynamic, switch_step=3, seed=0)
    return MAiFEnv(generator=gen, batch_size=[B], backend=backend, fov=5, seed=0, **kw)


def test_group_map_n_agents_and_agent_names_as_torchrl_wrappers():
    env = env_of(M=4)
    names = ["agent_0", "agent_1", "agent_2", "agent_3"]
    assert env.n_agents == 4 and env.agent_names == names
    assert env.group_map == {"agents": names}
    # the layout of MarlGroupMapType.ALL_IN_ONE_GROUP, keyed by the env's group
    assert env.group_map == MarlGroupMapType.ALL_IN_ONE_GROUP.get_group_map(env.agent_names)
    check_marl_grouping(env.group_map, env.agent_names)
    # every group of the map is a per-agent entry of that size in the specs
    for group, agents in env.group_map.items():
        assert env.full_action_spec[group].shape == (3, len(agents))
        assert env.full_observation_spec[group].shape == (3, len(agents))
    # callers get their own copies
    env.group_map["agents"].append("intruder")
    env.agent_names.clear()
    assert env.group_map == {"agents": names}


def _categorical_twin(backend, dynamic, steps=14, seed=0):
    onehot = env_of(backend, B=3, M=4, dynamic=dynamic, max_steps=6)
    index = env_of(backend, B=3, M=4, dynamic=dynamic, max_steps=6, categorical_actions=True)
    t1, t2 = onehot.reset(), index.reset()
    assert (t1 == t2).all()
    g = torch.Generator().manual_seed(seed)
    for _ in range(steps):
        a = torch.randint(0, 5, (3, 4), generator=g)
        t1.set(("agents", "action"), torch.nn.functional.one_hot(a, 5))
        t2.set(("agents", "action"), a)
        (s1, t1), (s2, t2) = onehot.step_and_maybe_reset(t1), index.step_and_maybe_reset(t2)
        assert (s1.exclude(("agents", "action")) == s2.exclude(("agents", "action"))).all()


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("dynamic", [False, True])
def test_categorical_actions(backend, dynamic):
    env = env_of(backend, dynamic=dynamic, categorical_actions=True)
    spec = env.full_action_spec["agents", "action"]
    assert spec.shape == (3, 4) and spec.dtype == torch.int64 and spec.n == 5
    check_env_specs(env)
    td = env.rand_action(env.reset())
    assert td["agents", "action"].shape == (3, 4) and spec.is_in(td["agents", "action"])
    # the same episodes as one-hot actions (auto-resets included)
    _categorical_twin(backend, dynamic)
    # one-hot actions into a categorical env (and back) name the option
    env.reset()
    td.set(("agents", "action"), torch.nn.functional.one_hot(td["agents", "action"], 5))
    with pytest.raises(ValueError, match="categorical_actions=True"):
        env.step(td)
    onehot_env = env_of(backend)
    td = onehot_env.reset()
    td.set(("agents", "action"), torch.zeros(3, 4, dtype=torch.int64))
    with pytest.raises(ValueError, match="build the env with categorical_actions=True"):
        onehot_env.step(td)


@pytest.mark.parametrize("backend", BACKENDS)
def test_group_carries_done_terminated_and_truncated(backend):
    env = env_of(backend, B=2, max_steps=3)
    for key in ("done", "terminated", "truncated"):
        spec = env.full_done_spec["agents", key]
        assert spec.shape == (2, 4, 1) and spec.dtype == torch.bool
    assert ("agents", "truncated") in env.done_keys
    check_env_specs(env)
    td = env.rollout(3, break_when_any_done=False)
    assert ("agents", "truncated") in td.keys(True) and ("next", "agents", "truncated") in td.keys(
        True
    )
    for key in ("done", "terminated", "truncated"):
        root = td["next", key]  # [B, T, 1]
        group = td["next", "agents", key]  # [B, T, M, 1]
        assert (group == root[:, :, None]).all()
    assert td["next", "agents", "truncated"][:, -1].all()  # random walks do not finish in 3


def _leaves(td: TensorDictBase):
    return [td.get(k) for k in td.keys(True, True)]


def _scribble(td: TensorDictBase) -> None:
    """Edit every returned tensor in place, as a careless user could."""
    for t in _leaves(td):
        if t.dtype == torch.bool:
            t.logical_not_()
        else:
            t.sub_(7)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("dynamic", [False, True])
def test_editing_returned_tensors_never_changes_the_env(backend, dynamic):
    clean, dirty = env_of(backend, dynamic=dynamic), env_of(backend, dynamic=dynamic)
    r1, r2 = clean.reset(), dirty.reset()
    assert (r1 == r2).all()
    _scribble(r2)
    g = torch.Generator().manual_seed(0)
    for _ in range(6):
        a = torch.nn.functional.one_hot(torch.randint(0, 5, (3, 4), generator=g), 5)
        t1 = clean.step(r1.select().set(("agents", "action"), a))["next"]
        t2 = dirty.step(r2.select().set(("agents", "action"), a.clone()))["next"]
        assert (t1 == t2).all(), "an edit of a returned tensor leaked into the env's state"
        assert (clean.position == dirty.position).all() and (clean.goal == dirty.goal).all()
        _scribble(t2)
        r1, r2 = t1, t2
    # no returned tensor shares memory with the env's state
    state = [clean.position, clean.goal, clean.step_count, clean._last_action, clean._flags]
    out = clean.step(t1.select().set(("agents", "action"), a))["next"]
    ptrs = {s.untyped_storage().data_ptr() for s in state}
    assert not ptrs & {t.untyped_storage().data_ptr() for t in _leaves(out)}


@pytest.mark.parametrize("exploration", ["greedy", "boltzmann", "epsilon"])
def test_maif_policies_drive_a_categorical_env(exploration):
    from torchrl.envs import TransformedEnv

    from maif.envs import PreferenceTransform
    from maif.modules import make_mfq_policy, make_mfq_value_network

    def env(categorical):
        gen = InstanceGenerator(10, 3, 4, density=0.1, seed=0)
        base = MAiFEnv(generator=gen, batch_size=[2], seed=0, categorical_actions=categorical)
        return TransformedEnv(base, PreferenceTransform(lam=0.5))

    net = make_mfq_value_network()
    index = make_mfq_policy(net, exploration=exploration, action_space="categorical", eps_init=0.5)
    onehot = make_mfq_policy(net, exploration="greedy")
    roll = env(True).rollout(3, index, break_when_any_done=False)
    assert (
        roll["agents", "action"].shape == (2, 3, 4)
        and roll["agents", "action"].dtype == torch.int64
    )
    if exploration == "greedy":  # the same greedy episode as the one-hot policy on a one-hot env
        ref = env(False).rollout(3, onehot, break_when_any_done=False)
        assert (ref["agents", "action"].argmax(-1) == roll["agents", "action"]).all()
        assert (ref["next", "agents", "position"] == roll["next", "agents", "position"]).all()
    with pytest.raises(
        ValueError, match="one-hot actions\\? this env has categorical_actions=True"
    ):
        env(True).rollout(2, onehot)
    with pytest.raises(ValueError, match="action_space must be 'one-hot'"):
        make_mfq_policy(net, action_space="index")
