"""A finished episode is never stepped on silently (issue 10, item 10): stepping an env whose
episode ended raises a RuntimeError naming the envs; TorchRL's auto-resetting paths
(``step_and_maybe_reset``, collectors, ``rollout``) and partial steps (a ``"_step"`` mask)
still work."""

from __future__ import annotations

import pytest
import torch
from torchrl.collectors import Collector
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import RandomPolicy

from maif.envs import MAiFEnv, PreferenceTransform, instances_from_maps, parse_actions

BACKENDS = ["torch", "numba"]


def corridor_env(backend, B=3, max_steps=4):
    # one agent one cell left of its goal: "R" terminates at once, "W" waits until truncation
    return MAiFEnv(
        instances=instances_from_maps("aA.."), batch_size=[B], max_steps=max_steps, backend=backend
    )


def actions(letters: str) -> torch.Tensor:
    """One letter per env (one agent each) -> one-hot [B, 1, 5] int64."""
    return torch.cat([parse_actions(c) for c in letters]).to(torch.int64)


@pytest.mark.parametrize("backend", BACKENDS)
def test_stepping_a_finished_episode_raises_and_names_the_envs(backend):
    env = corridor_env(backend)
    td = env.reset()
    out = env.step(td.set(("agents", "action"), actions("RWR")))["next"]
    assert out["terminated"].flatten().tolist() == [True, False, True]
    nxt = out.clone().set(("agents", "action"), actions("WWW"))
    with pytest.raises(RuntimeError, match=r"envs \[0, 2\] finished their episode") as info:
        env.step(nxt)
    assert "_reset" in str(info.value) and "step_and_maybe_reset" in str(info.value)
    # nothing moved, nothing was paid again
    assert env.step_count.tolist() == [1, 1, 1]
    # a truncated episode is finished too
    env = corridor_env(backend, B=1, max_steps=2)
    td = env.reset()
    for _ in range(2):
        td = env.step(td.set(("agents", "action"), actions("W")))["next"]
    assert td["truncated"].all()
    with pytest.raises(RuntimeError, match=r"envs \[0\] finished"):
        env.step(td.set(("agents", "action"), actions("W")))
    # a reset makes it steppable again
    td = env.reset()
    assert not env.step(td.set(("agents", "action"), actions("W")))["next", "done"].any()


@pytest.mark.parametrize("backend", BACKENDS)
def test_step_and_maybe_reset_and_a_partial_reset_continue(backend):
    env = corridor_env(backend)
    td = env.reset()
    rewards = []
    for letters in ("RWR", "RRW", "WRR"):
        td.set(("agents", "action"), actions(letters))
        out, td = env.step_and_maybe_reset(td)
        rewards.append(out["next", "agents", "reward"][:, 0, 0])
    # each arrival pays the goal reward once, in its own episode
    expected = [[3.0, -0.075, 3.0], [3.0, 3.0, -0.075], [-0.075, 3.0, 3.0]]
    assert torch.equal(torch.stack(rewards), torch.tensor(expected))
    assert env.step_count.tolist() == [1, 0, 0]
    # manual partial resets through the "_reset" mask: only a reset env may go on
    td = env.step(td.set(("agents", "action"), actions("RWW")))["next"]
    td = env.reset(td.set("_reset", torch.tensor([[False], [True], [False]])))
    assert env.step_count.tolist() == [2, 0, 1]  # env 0 arrived, env 1 was reset
    with pytest.raises(RuntimeError, match=r"envs \[0\] finished"):
        env.step(td.set(("agents", "action"), actions("WWW")))
    td = env.reset(td.exclude("next").set("_reset", torch.tensor([[True], [False], [False]])))
    assert env.step_count.tolist() == [0, 0, 1]
    env.step(td.set(("agents", "action"), actions("WWW")))
    assert env.step_count.tolist() == [1, 1, 2]


@pytest.mark.parametrize("backend", BACKENDS)
def test_partial_steps_leave_finished_envs_out(backend):
    env = corridor_env(backend)
    td = env.reset()
    td = env.step(td.set(("agents", "action"), actions("RWW")))["next"]
    before = env.position.clone()
    td.set(("agents", "action"), actions("WRW")).set(
        "_step", torch.tensor([[False], [True], [True]])
    )
    out = env.step(td)["next"]
    assert env.step_count.tolist() == [1, 2, 2]
    assert (env.position[0] == before[0]).all()  # env 0 sat out
    # its entries describe its unchanged state: no reward, still done
    assert out["agents", "reward"][0].abs().sum() == 0 and out["done"].flatten().tolist() == [
        True,
        True,
        False,
    ]
    assert (out["agents", "position"][0] == before[0]).all()
    # the next step of env 0 without the mask still refuses
    td = out.clone().set(("agents", "action"), actions("WWW"))
    with pytest.raises(RuntimeError, match=r"envs \[0, 1\] finished"):
        env.step(td)


@pytest.mark.parametrize("backend", BACKENDS)
def test_an_env_left_out_of_a_step_keeps_its_goals_at_its_switch_step(backend):
    from tensordict import TensorDict

    from maif.envs import InstanceGenerator

    insts = InstanceGenerator(10, 3, 3, dynamic=True, switch_step=3, seed=0).sample(2)
    env = MAiFEnv(instances=insts, batch_size=[2], max_steps=2, backend=backend)
    wait = TensorDict(
        {"agents": {"action": torch.nn.functional.one_hot(torch.full((2, 3), 4), 5)}}, [2]
    )
    td = env.reset()
    for _ in range(2):  # both truncated at step 2, one step before their switch
        td = env.step(td.update(wait))["next"]
    td = env.reset(td.set("_reset", torch.tensor([[False], [True]])))
    state = {
        k: getattr(env, k)[0].clone() for k in ("goal", "_static", "_goal_offsets", "_distance")
    }
    env.step(td.update(wait).set("_step", torch.tensor([[False], [True]])))
    assert env.step_count.tolist() == [2, 1]
    for name, value in state.items():  # env 0 sat out: no switch
        assert torch.equal(getattr(env, name)[0], value), name
    assert torch.equal(env.goal[0], insts["goals"][0])


@pytest.mark.parametrize("backend", BACKENDS)
def test_collector_and_rollout_run_across_episode_ends(backend):
    env = TransformedEnv(corridor_env(backend, B=2, max_steps=3), PreferenceTransform(seed=0))
    collector = Collector(
        env, RandomPolicy(env.full_action_spec), frames_per_batch=16, total_frames=48
    )
    episodes = 0
    for batch in collector:
        episodes += int(batch["next", "done"].sum())
        assert (batch["next", "agents", "reward"][..., 0] <= 3.0).all()
    collector.shutdown()
    assert episodes >= 48 // 3
    roll = env.rollout(12, RandomPolicy(env.full_action_spec), break_when_any_done=False)
    assert roll.shape == (2, 12) and int(roll["next", "done"].sum()) >= 8
    # counts restart with every episode: the goal reward is never paid twice in one
    goal = roll["next", "agents", "reward"][:, :, 0, 0] == 3.0
    assert (roll["next", "terminated"][..., 0] == goal).all()
    # a rollout that stops at the first end hands back a finished env: it must be reset
    roll = env.rollout(12, RandomPolicy(env.full_action_spec))
    last = roll[:, -1]["next"].set(("agents", "action"), actions("WW"))
    with pytest.raises(RuntimeError, match="finished their episode"):
        env.step(last)
