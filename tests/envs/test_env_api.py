"""TorchRL contracts of MAiFEnv: specs, collectors, replay buffers, transforms, seeding."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import Compose, RewardSum, StepCounter, TransformedEnv
from torchrl.envs.utils import RandomPolicy, check_env_specs, step_mdp

from maif.data import save_instances
from maif.envs import InstanceGenerator, MAiFEnv, PreferenceTransform, parse_actions


def sampled_env(B=3, **kw):
    gen = InstanceGenerator(map_size=12, formation_size=3, num_agents=4, seed=0)
    return MAiFEnv(generator=gen, batch_size=[B], seed=0, **kw)


def test_check_env_specs_sampled():
    check_env_specs(sampled_env())


def test_check_env_specs_instances(tmp_path):
    gen = InstanceGenerator(map_size=12, formation_size=3, num_agents=4, dynamic=True, seed=0)
    save_instances(gen.sample(5), tmp_path / "set")
    env = MAiFEnv(instances=tmp_path / "set", batch_size=[2])
    check_env_specs(env)


def test_check_env_specs_with_transforms():
    env = TransformedEnv(
        sampled_env(max_steps=5),
        Compose(
            PreferenceTransform(seed=0),
            StepCounter(),
            RewardSum(in_keys=[("agents", "reward")], out_keys=[("agents", "episode_reward")]),
        ),
    )
    check_env_specs(env)
    td = env.rollout(12, break_when_any_done=False)
    # the 2-objective reward is summed per objective and reset with the episode
    ep = td["next", "agents", "episode_reward"]
    assert ep.shape == (3, 12, 4, 2)
    r = td["next", "agents", "reward"]
    assert torch.allclose(ep[:, 4], r[:, :5].sum(1))
    assert torch.allclose(ep[:, 5], r[:, 5])
    assert td["step_count"][:, 5].flatten().tolist() == [0, 0, 0]
    # preferences are drawn at each reset and carried through the episode
    lam = td["preference"][..., 0]
    assert (lam[:, :5] == lam[:, :1]).all() and (lam[:, 5] != lam[:, 4]).all()
    assert torch.allclose(td["preference"].sum(-1), torch.ones(3, 12))


def test_fixed_preference_and_bad_lambda():
    env = TransformedEnv(sampled_env(), PreferenceTransform(lam=0.25))
    assert env.reset()["preference"][:, 0].tolist() == [0.25] * 3
    with pytest.raises(ValueError, match="lam"):
        PreferenceTransform(lam=1.5)


def test_collector_into_replay_buffer():
    env = TransformedEnv(sampled_env(B=2, max_steps=8), PreferenceTransform(seed=0))
    collector = Collector(
        env, RandomPolicy(env.full_action_spec), frames_per_batch=20, total_frames=40
    )
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100))
    n = 0
    for batch in collector:
        assert batch.batch_size == (2, 10)
        rb.extend(batch.reshape(-1))
        n += batch.numel()
    collector.shutdown()
    assert len(rb) == n == 40
    sample = rb.sample(8)
    assert sample["agents", "observation"].shape == (8, 4, 6, 9, 9)
    assert sample["agents", "observation"].dtype == torch.uint8
    assert sample["next", "agents", "reward"].shape == (8, 4, 2)
    assert sample["preference"].shape == (8, 2)


def test_seeded_and_reproducible():
    def roll(seed):
        env = sampled_env(B=2)
        env.set_seed(seed)
        td = env.reset()
        outs = [td["agents", "position"]]
        g = torch.Generator().manual_seed(1)
        for _ in range(5):
            a = torch.randint(0, 5, (2, 4), generator=g)
            td.set(("agents", "action"), torch.nn.functional.one_hot(a, 5).bool())
            td = env.step(td)["next"]
            outs.append(td["agents", "position"])
        return torch.stack(outs)

    assert (roll(3) == roll(3)).all()
    assert not (roll(3) == roll(4)).all()


def test_generator_seed_gives_same_instances():
    a = InstanceGenerator(20, 5, 6, seed=7).sample(4)
    b = InstanceGenerator(20, 5, 6, seed=7).sample(4)
    assert (a == b).all()
    assert not (a["grid"] == InstanceGenerator(20, 5, 6, seed=8).sample(4)["grid"]).all()


def test_generator_protocol():
    L, f, M = 24, 5, 7
    td = InstanceGenerator(L, f, M, density=0.1, dynamic=True, seed=0).sample(6)
    grid = td["grid"]
    assert (grid.sum((1, 2)) == int((L * L - 2 * f * f) * 0.1)).all()
    assert not grid[:, :f, :f].any() and not grid[:, -f:, -f:].any()
    assert ((td["starts"] >= 0) & (td["starts"] < f)).all()
    assert (td["goals"] == td["starts"] + (L - f)).all()
    assert ((td["goals_switch"] >= L - f) & (td["goals_switch"] < L)).all()
    assert (td["switch_step"] == 30).all()
    for key in ("starts", "goals_switch"):
        flat = td[key][..., 0] * L + td[key][..., 1]
        assert (flat.sort(1).values.diff(dim=1) > 0).all()


def test_generator_training_ranges_pad_with_obstacles():
    gen = InstanceGenerator((10, 16), (3, 4), (2, 5), density=(0.0, 0.2), seed=0)
    td = gen.sample(8)
    assert td["grid"].shape[-1] <= 16
    env = MAiFEnv(generator=gen, batch_size=[4], num_agents=3)
    td = env.reset()
    assert env.grid.shape == (4, 16, 16)
    assert td["agents", "position"].shape == (4, 3, 2)
    with pytest.raises(ValueError, match="num_agents"):
        MAiFEnv(generator=gen, batch_size=[2])


def test_rollout_terminates_everyone_in_formation_when_walking_together():
    # an empty map: moving every agent right-down along the same path keeps F = 0
    gen = InstanceGenerator(map_size=8, formation_size=2, num_agents=3, density=0.0, seed=1)
    env = MAiFEnv(generator=gen, batch_size=[1])
    td = env.reset()
    for moves in ["DDD"] * 6 + ["RRR"] * 6:
        td.set(("agents", "action"), parse_actions(moves))
        td = env.step(td)["next"]
        assert td["formation_deviation"].item() == 0
    assert td["terminated"].all()
    assert td["agents", "reward"][0, :, 0].tolist() == [3.0] * 3


def test_reset_returns_fresh_flags_and_observations():
    env = sampled_env()
    td = env.reset()
    assert not td["done"].any() and td["agents", "done"].shape == (3, 4, 1)
    assert td["formation_deviation"].abs().sum() == 0  # starts are in formation
    assert isinstance(td, TensorDict)


@pytest.mark.parametrize("backend", ["torch", "numba"])
def test_returned_positions_and_goals_survive_later_resets_and_switches(backend):
    """Steps hand out the env's position / goal tensors without a copy: resets and formation
    switches must not write into tensordicts returned earlier (copy on write)."""
    insts = InstanceGenerator(12, 3, 3, dynamic=True, switch_step=1, seed=0).sample(2)
    env = MAiFEnv(instances=insts, batch_size=[2], backend=backend)
    td = env.reset()
    first_goal = td["agents", "goal"].clone()
    td.set(("agents", "action"), parse_actions("RRR", "DDD"))
    out = env.step(td)["next"]  # step 1: the switch happens here
    assert not torch.equal(out["agents", "goal"], first_goal)
    assert torch.equal(td["agents", "goal"], first_goal)
    saved = out["agents", "position"].clone(), out["agents", "goal"].clone()
    env.reset(TensorDict({"_reset": torch.tensor([[True], [False]])}, [2]))
    assert torch.equal(out["agents", "position"], saved[0])
    assert torch.equal(out["agents", "goal"], saved[1])


def test_type_checked_steps_match_the_fast_path():
    """``_step_proc_data`` is skipped (``_step`` writes every key); with TorchRL's type checks
    on it runs, and the step is the same."""
    fast = sampled_env(B=2)
    checked = sampled_env(B=2)
    checked._run_type_checks = True
    outs = []
    for env in (fast, checked):
        env.set_seed(3)
        td = env.reset()
        td.set(("agents", "action"), torch.nn.functional.one_hot(torch.full((2, 4), 1), 5))
        outs.append(env.step(td)["next"])
    assert (outs[0] == outs[1]).all()
    assert set(outs[0].keys(True, True)) == set(outs[1].keys(True, True))


def _same_step(a: TensorDict, b: TensorDict) -> bool:
    keys = [("agents", k) for k in ("observation", "relative_position", "mean_action", "reward")]
    keys += [("agents", "position"), ("agents", "goal"), "done", "terminated"]
    return all(torch.equal(a[k], b[k]) for k in keys)


@pytest.mark.parametrize("backend", ["torch", "numba"])
def test_subset_carries_on_with_those_envs(backend):
    """A subset taken mid-episode steps exactly as those envs of the full batch do, across a
    formation switch, and leaves the full env untouched."""
    insts = InstanceGenerator(12, 3, 3, dynamic=True, switch_step=3, seed=4).sample(4)
    env = MAiFEnv(instances=insts, batch_size=[4], backend=backend)
    td = step_mdp(env.step(env.rand_action(env.reset())))  # step 1: the switch is pending
    before = env.position.clone()
    pick = torch.tensor([3, 1])
    sub = env.subset(pick)
    assert torch.equal(env.position, before) and sub.batch_size == torch.Size([2])
    assert sub.instance_index.tolist() == [0, 1] and sub.step_count.tolist() == [1, 1]
    std = td[pick]
    gen = torch.Generator().manual_seed(0)
    steps = 0
    while not td["done"][pick].any() and steps < 10:
        action = torch.nn.functional.one_hot(torch.randint(0, 5, (4, 3), generator=gen), 5)
        td.set(("agents", "action"), action)
        td.set("_step", ~td["done"])  # other envs of the batch may have ended
        std.set(("agents", "action"), action[pick])
        full, part = env.step(td), sub.step(std)
        assert _same_step(full["next"][pick], part["next"])
        td, std = step_mdp(full), step_mdp(part)
        steps += 1
    assert steps > 3  # past the switch
    assert torch.equal(sub.goal, env.goal[pick])
    assert torch.equal(sub.step_count, env.step_count[pick])


def test_subset_of_a_finished_env_refuses_a_step_and_bad_subsets_name_the_problem():
    env = sampled_env(B=3)
    td = env.reset()
    sampled = env.subset([1])  # sampled mode: the same generator, env 1's state
    assert torch.equal(sampled.position, env.position[[1]]) and sampled.generator is env.generator
    assert sampled.reset()["agents", "position"].shape == (1, 4, 2)
    env._flags[:, 2] = True  # env 2's episode ended
    sub = env.subset(torch.tensor([False, False, True]))
    with pytest.raises(RuntimeError, match=r"envs \[0\] finished"):
        sub.step(sub.rand_action(td[[2]]))
    with pytest.raises(ValueError, match="env index 3 is off the batch"):
        env.subset([0, 3])
    with pytest.raises(ValueError, match="distinct"):
        env.subset([1, 1])
    with pytest.raises(ValueError, match=r"shape \[3\]"):
        env.subset(torch.tensor([True, False]))
    with pytest.raises(ValueError, match="at least one env"):
        env.subset([])
    with pytest.raises(ValueError, match="a mask with none"):
        env.subset(torch.zeros(3, dtype=torch.bool))
    with pytest.raises(ValueError, match="env indices or a"):
        env.subset(torch.tensor([0.0]))
    fresh = MAiFEnv(instances=InstanceGenerator(12, 3, 3, seed=0).sample(2), batch_size=[2])
    with pytest.raises(RuntimeError, match="env 1 plays no instance yet"):
        fresh.subset([1])
