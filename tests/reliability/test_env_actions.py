"""One action rule for both backends (issue 10, item 9): a one-hot row holds exactly one entry
equal to 1 and zeros elsewhere (no NaN / inf); an index action is an integer in 0..4. Both
backends raise the same ValueError, naming the env, the agent and the value, and change nothing.
The action spec is int64 one-hot, as TorchRL's VMAS wrapper and what its Q-value modules write."""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from tensordict.nn import TensorDictModule
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs.utils import RandomPolicy
from torchrl.modules import EGreedyModule, QValueModule

from maif.envs import InstanceGenerator, MAiFEnv
from maif.modules import make_mfq_policy, make_mfq_value_network

BACKENDS = ["torch", "numba"]


def env_of(backend, B=3, M=4, fov=5, **kw):
    gen = InstanceGenerator(10, 3, M, density=0.1, seed=0)
    return MAiFEnv(generator=gen, batch_size=[B], backend=backend, fov=fov, seed=0, **kw)


def valid_actions(B=3, M=4, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.nn.functional.one_hot(torch.randint(0, 5, (B, M), generator=g), 5)


# the probes of the issue: each was accepted by one backend or both
BAD_ROWS = [
    [2, -1, 0, 0, 0],
    [256, 1, 0, 0, 0],
    [257, 0, 0, 0, 0],
    [math.nan, 1, 0, 0, 0],
    [1, 0.9, 0, 0, 0],
    [1, 0, 0, 0, math.inf],
    [0, 0, 0, 0, 0],
    [1, 1, 0, 0, 0],
    [0, 0, -1, 0, 0],
]


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("row", BAD_ROWS, ids=str)
def test_bad_one_hot_rows_raise_the_same_error(backend, row):
    env = env_of(backend)
    td = env.reset()
    a = valid_actions().to(torch.float64)
    a[2, 1] = torch.tensor(row, dtype=torch.float64)
    a[2, 3] = torch.tensor(row, dtype=torch.float64)  # only the first bad agent is named
    if all(float(v).is_integer() for v in row):
        a = a.to(torch.int64)  # integer probes in the spec's dtype
    position = env.position.clone()
    td.set(("agents", "action"), a)
    with pytest.raises(ValueError) as info:
        env.step(td)
    msg = str(info.value)
    assert "action of agent 1 in env 2 is not one-hot" in msg
    assert str(a[2, 1].tolist()) in msg and "exactly one entry equal to 1" in msg
    # nothing changed: the next valid step is the episode's first, and valid one-hot rows of
    # any dtype step exactly as the spec's int64
    assert env.step_count.tolist() == [0, 0, 0] and (env.position == position).all()
    ref = env_of(backend)
    t_ref = ref.reset().set(("agents", "action"), valid_actions())
    for dtype in (torch.bool, torch.uint8, torch.int32, torch.float32, torch.float16):
        td = td.exclude("next").set(("agents", "action"), valid_actions().to(dtype))
        out = env.step(td)["next"]
        assert (out == ref.step(t_ref.exclude("next"))["next"]).all()
        env.reset(), ref.reset()


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("value", [-1, 5, 1000])
def test_bad_index_actions_raise(backend, value):
    env = env_of(backend, categorical_actions=True)
    td = env.reset()
    a = torch.zeros(3, 4, dtype=torch.int64)
    a[1, 2] = value
    td.set(("agents", "action"), a)
    with pytest.raises(
        ValueError,
        match=rf"action of agent 2 in env 1 is not an action index in 0\.\.4.*got {value}",
    ):
        env.step(td)
    td.set(("agents", "action"), a.float().clamp(0, 4))
    with pytest.raises(ValueError, match="must be an integer tensor, got torch.float32"):
        env.step(td)
    assert env.step_count.tolist() == [0, 0, 0]


entries = st.sampled_from([0.0, 1.0, 2.0, -1.0, 0.5, 256.0, math.nan, math.inf])


@pytest.mark.slow
@settings(max_examples=60, deadline=None)
@given(
    st.integers(1, 3),
    st.integers(1, 4),
    st.lists(
        st.tuples(st.integers(0, 2), st.integers(0, 3), st.integers(0, 4), entries), max_size=3
    ),
    st.sampled_from([torch.float32, torch.int64, torch.bool]),
    st.booleans(),
    st.integers(0, 1000),
)
def test_backends_agree_on_invalid_actions(B, M, edits, dtype, categorical, seed):
    """Random corruptions of valid actions: both backends raise the same error, or both step
    to the same state."""

    def make(backend):
        gen = InstanceGenerator(8, 2, M, density=0.1, seed=seed)
        return MAiFEnv(
            generator=gen,
            batch_size=[B],
            backend=backend,
            fov=3,
            max_steps=4,
            categorical_actions=categorical,
        )

    a = valid_actions(B, M, seed).to(torch.float64)
    if categorical:
        a = a.argmax(-1).to(torch.float64)
    for b, i, k, v in edits:
        if b < B and i < M:
            if categorical:
                a[b, i] = v
            else:
                a[b, i, k] = v
    if dtype == torch.int64:
        a = torch.nan_to_num(a, nan=3.0, posinf=9.0).to(torch.int64)
    elif dtype == torch.bool:
        a = torch.nan_to_num(a, nan=1.0).to(torch.bool)
    else:
        a = a.to(dtype)
    outcomes = []
    for backend in BACKENDS:
        env = make(backend)
        td = env.reset().set(("agents", "action"), a.clone())
        try:
            outcomes.append(env.step(td)["next"].exclude(("agents", "action")))
        except ValueError as e:
            outcomes.append(str(e))
    first, second = outcomes
    if isinstance(first, str) or isinstance(second, str):
        assert first == second
    else:
        assert (first == second).all()


def test_action_spec_is_int64_one_hot_and_holds_the_policies_actions():
    env = env_of("numba", B=2, fov=9)
    spec = env.full_action_spec["agents", "action"]
    assert spec.dtype == torch.int64
    td = env.reset().set("preference", torch.tensor([[0.5, 0.5]] * 2))
    mfq = make_mfq_policy(make_mfq_value_network(), exploration="boltzmann")
    assert spec.is_in(mfq(td.clone())["agents", "action"])
    # TorchRL's own Q-value modules write int64 one-hot
    logits = TensorDictModule(
        lambda obs: torch.randn(*obs.shape[:2], 5),  # no ties (QValueModule marks every tie)
        in_keys=[("agents", "observation")],
        out_keys=[("agents", "action_value")],
    )
    qvalue = QValueModule(
        action_space="one-hot",
        action_value_key=("agents", "action_value"),
        out_keys=[("agents", "action"), ("agents", "action_value"), ("agents", "chosen")],
    )
    explore = EGreedyModule(spec, eps_init=0.5, action_key=("agents", "action"))
    out = explore(qvalue(logits(td.clone())))
    assert out["agents", "action"].dtype == torch.int64 and spec.is_in(out["agents", "action"])


def test_replay_buffer_takes_random_then_policy_rollouts():
    env = env_of("numba", B=2, fov=9, max_steps=5)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100))
    rb.extend(
        env.rollout(4, RandomPolicy(env.full_action_spec), break_when_any_done=False).reshape(-1)
    )

    def policy(td):  # the MFC-EQ policy's action, nothing else
        td.set("preference", torch.tensor([[0.5, 0.5]] * 2))
        return td.set(("agents", "action"), mfq(td.clone())["agents", "action"]).exclude(
            "preference"
        )

    mfq = make_mfq_policy(make_mfq_value_network(), exploration="greedy")
    rb.extend(env.rollout(4, policy, break_when_any_done=False).reshape(-1))
    assert len(rb) == 16 and rb.sample(4)["agents", "action"].dtype == torch.int64
