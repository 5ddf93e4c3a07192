"""``InstanceMixture``: several instance generators in one batch (issue 15), and ``MAiFEnv`` on
its batches (static and dynamic formations side by side, both backends)."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from maif.data import make_instance_set, validate_instances
from maif.envs import InstanceGenerator, InstanceMixture, MAiFEnv
from maif.envs.generator import pad_grids
from maif.envs.grid import parse_map
from maif.metrics import formation_deviation

BACKENDS = ["torch", "numba"]


def three(seed: int = 0, weights=(5, 3, 2)) -> InstanceMixture:
    """8x8 paper static | 10x10 paper static | 8x8 paper dynamic, weights 5 : 3 : 2."""
    return InstanceMixture(
        [
            InstanceGenerator(8, 3, 2),
            InstanceGenerator(10, 3, 2),
            InstanceGenerator(8, 3, 2, dynamic=True, switch_step=4),
        ],
        weights=list(weights),
        seed=seed,
    )


def component_of(td: TensorDict) -> torch.Tensor:
    """Which component of :func:`three` made each instance: a 10x10 map is free somewhere in
    rows 8-9 (its bottom-right corner square is obstacle-free), a padded 8x8 map never is; a
    dynamic instance switches at step 4, a static one carries switch_step 0."""
    ten = ~td["grid"][:, 8:, :].flatten(1).all(1)
    dynamic = td["switch_step"] == 4
    assert not (ten & dynamic).any()
    assert ((td["switch_step"] == 0) == ~dynamic).all()
    return torch.where(ten, 1, torch.where(dynamic, 2, 0))


def test_proportions_follow_the_weights_over_many_draws():
    mix = three(seed=0)
    comps = torch.cat([component_of(mix.sample(200)) for _ in range(10)])
    share = torch.bincount(comps, minlength=3).double() / comps.numel()
    # 2000 draws: the standard error of a share is <= 0.012, so 0.04 is > 3 sigma
    assert share.tolist() == pytest.approx([0.5, 0.3, 0.2], abs=0.04)
    # the uniform default
    uniform = InstanceMixture([InstanceGenerator(8, 3, 2), InstanceGenerator(10, 3, 2)], seed=1)
    ten = torch.cat([~uniform.sample(250)["grid"][:, 8:].flatten(1).all(1) for _ in range(4)])
    assert float(ten.double().mean()) == pytest.approx(0.5, abs=0.05)


def test_choose_is_exact_for_extreme_weights():
    mix = InstanceMixture(
        [InstanceGenerator(8, 3, 2), InstanceGenerator(10, 3, 2)], weights=[0.0, 2.0], seed=0
    )
    assert mix.weights.tolist() == [0.0, 1.0]
    assert (mix.choose(500) == 1).all()  # a zero weight never draws its component
    last_zero = InstanceMixture([InstanceGenerator(8, 3, 2)] * 3, weights=[0.1, 0.2, 0.0], seed=0)
    assert last_zero._cum.tolist() == [pytest.approx(1 / 3), 1.0, 1.0]
    assert set(last_zero.choose(2000).tolist()) == {0, 1}


def test_shapes_padding_and_dynamic_keys():
    mix = three(seed=3)
    assert (mix.num_agents, mix.max_map_size, mix.map_size, mix.dynamic) == (2, 10, (8, 10), True)
    td = mix.sample(40)
    assert td.batch_size == torch.Size([40])
    assert td["grid"].shape == (40, 10, 10) and td["grid"].dtype == torch.bool
    assert td["starts"].shape == td["goals"].shape == td["goals_switch"].shape == (40, 2, 2)
    assert td["switch_step"].dtype == torch.int64
    comps = component_of(td)
    assert set(comps.tolist()) == {0, 1, 2}
    small = comps != 1  # 8x8 maps: padded with obstacles at the bottom and right
    assert td["grid"][small][:, 8:, :].all() and td["grid"][small][:, :, 8:].all()
    # paper layout: goals = starts + (L - f, L - f), F(0) = 0
    L = torch.where(comps == 1, 10, 8)
    assert (td["goals"] - td["starts"] == (L - 3).view(-1, 1, 1)).all()
    static = td["switch_step"] == 0
    assert (td["goals_switch"][static] == td["goals"][static]).all()
    dyn = ~static  # switched goals: distinct cells of the bottom-right 3x3 square of the 8x8 map
    sw = td["goals_switch"][dyn]
    assert ((sw >= 5) & (sw < 8)).all() and (sw[:, 0] != sw[:, 1]).any(-1).all()
    validate_instances(td)  # switch_step 0 with goals_switch = goals is a valid instance set
    for i in range(40):
        assert float(formation_deviation(td["starts"][i], td["goals"][i])) == 0.0


def test_all_static_or_all_dynamic_components_keep_their_own_keys():
    static = InstanceMixture([InstanceGenerator(8, 3, 2), InstanceGenerator(10, 3, 2)], seed=0)
    assert not static.dynamic
    assert set(static.sample(6).keys()) == {"grid", "starts", "goals"}
    dyn = InstanceMixture(
        [
            InstanceGenerator(8, 3, 2, dynamic=True, switch_step=5),
            InstanceGenerator(10, 3, 2, dynamic=True, switch_step=7),
        ],
        seed=0,
    )
    steps = dyn.sample(50)["switch_step"]
    assert set(steps.tolist()) == {5, 7}  # each component's own switch step


def test_drawn_order_and_each_component_sampling_its_share():
    """Instance i is the next instance of component choice[i]: the mixture equals its
    components sampled by hand with the same seeds."""
    gens = [InstanceGenerator(8, 3, 2, seed=10), InstanceGenerator(10, 3, 2, seed=11)]
    mix = InstanceMixture(gens, weights=[1, 1])  # seed=None: the components keep their seeds
    rng_state = mix.rng.get_state()
    td = mix.sample(12)
    mix.rng.set_state(rng_state)
    choice = mix.choose(12)
    ref = [InstanceGenerator(8, 3, 2, seed=10), InstanceGenerator(10, 3, 2, seed=11)]
    for k in (0, 1):
        idx = (choice == k).nonzero().squeeze(-1)
        expected = pad_grids(ref[k].sample(len(idx), num_agents=2), 10)
        assert (td[idx] == expected).all()


def test_reproducible_for_a_seed_and_reseeded_by_manual_seed():
    a, b = three(seed=7), three(seed=7)
    first = a.sample(16)
    assert (first == b.sample(16)).all()
    assert not (a.sample(16)["grid"] == first["grid"]).all()  # the stream moves on
    a.manual_seed(7)
    assert (a.sample(16) == first).all()  # manual_seed(seed) == a mixture built with seed
    c = three(seed=8).sample(16)
    assert not (c["grid"] == first["grid"]).all()
    # the env's set_seed reseeds it too
    env = MAiFEnv(generator=three(), batch_size=[4])
    env.set_seed(5)
    pos = env.reset()["agents", "position"]
    env.set_seed(5)
    assert torch.equal(env.reset()["agents", "position"], pos)


def test_agent_count_ranges_are_drawn_once_per_call():
    mix = InstanceMixture(
        [InstanceGenerator(8, 3, (2, 4)), InstanceGenerator(10, 3, (2, 4))], seed=0
    )
    assert mix.num_agents == (2, 4) and mix.max_agents == 4
    counts = {mix.sample(5)["starts"].shape[1] for _ in range(20)}
    assert counts == {2, 3, 4}
    assert mix.sample(5, num_agents=3)["starts"].shape == (5, 3, 2)


@pytest.mark.parametrize(
    "generators, weights, match",
    [
        ([], None, "at least one component generator"),
        ([InstanceGenerator(8, 3, 2), InstanceGenerator(8, 3, 3)], None, "component 1 has num_"),
        ([InstanceGenerator(8, 3, 2), "gen"], None, "component 1 is a str, not an Instance"),
        ([InstanceGenerator(8, 3, 2)] * 2, [1.0], "weights has 1 entries"),
        ([InstanceGenerator(8, 3, 2)] * 2, [1.0, -0.5], "weight of component 1 is -0.5"),
        ([InstanceGenerator(8, 3, 2)] * 2, [0.0, 0.0], "weights sum to 0.0"),
        ([InstanceGenerator(8, 3, 2)] * 2, [1.0, float("nan")], "component 1 is nan"),
    ],
)
def test_bad_mixtures_are_refused(generators, weights, match):
    with pytest.raises(ValueError, match=match):
        InstanceMixture(generators, weights=weights)


def test_bad_sample_count():
    with pytest.raises(ValueError, match="number of instances must be >= 1"):
        three().sample(0)


def test_inputs_are_not_modified():
    weights = torch.tensor([5.0, 3.0, 2.0])
    gens = [InstanceGenerator(8, 3, 2), InstanceGenerator(10, 3, 2), InstanceGenerator(8, 3, 2)]
    InstanceMixture(gens, weights=weights, seed=0).sample(4)
    assert weights.tolist() == [5.0, 3.0, 2.0]
    td = InstanceGenerator(8, 3, 2, seed=0).sample(2)
    grid = td["grid"].clone()
    out = pad_grids(td, 10)
    assert td["grid"].shape == (2, 8, 8) and torch.equal(td["grid"], grid)
    assert out["grid"].shape == (2, 10, 10) and out["starts"] is td["starts"]
    assert pad_grids(td, 8) is td
    with pytest.raises(ValueError, match="cannot pad 8x8 grids to the smaller size 6x6"):
        pad_grids(td, 6)


@pytest.mark.parametrize("backend", BACKENDS)
def test_env_samples_the_mixture(backend):
    mix = three(seed=0, weights=(1, 1, 2))  # more dynamic instances
    env = MAiFEnv(generator=mix, batch_size=[6], backend=backend, max_steps=12)
    assert (env.H, env.W, env.dynamic, env.num_agents) == (10, 10, True, 2)
    check_env_specs(env)
    td = env.rollout(12, break_when_any_done=False)
    assert td["agents", "observation"].shape == (6, 12, 2, 6, 9, 9)
    assert td["next", "agents", "reward"].shape == (6, 12, 2, 2)
    # the dynamic envs' goals switch at step 4, the static ones' never (switch_step 0)
    assert not td["next", "done"][:, :-1].any()  # one instance per env over the rollout
    moved = (td["next", "agents", "goal"] != td["agents", "goal"][:, :1]).flatten(2).any(-1)
    switched = moved.any(-1)
    assert 0 < int(switched.sum()) < 6
    assert (moved[switched, 3:] == moved[switched, 3:4]).all() and not moved[:, :3].any()


def _mixed_pair() -> TensorDict:
    """Two 1x4 instances "a.A.": a static one (goals_switch = goals, switch_step 0) and a
    dynamic one whose goal moves to the far end (0, 3) at step 2."""
    a = parse_map("a.A.")
    static = make_instance_set(**a, goals_switch=a["goals"], switch_step=0)
    dynamic = make_instance_set(**a, goals_switch=torch.tensor([[0, 3]]), switch_step=2)
    return torch.cat([static, dynamic])


@pytest.mark.parametrize("backend", BACKENDS)
def test_golden_static_instance_in_a_mixed_batch_terminates_as_alone(backend):
    pair = _mixed_pair()
    validate_instances(pair)
    mixed = MAiFEnv(instances=pair, batch_size=[2], backend=backend)
    alone = MAiFEnv(instances=pair[:1].exclude("goals_switch", "switch_step"), backend=backend)
    assert mixed.dynamic and not alone.dynamic
    right = torch.nn.functional.one_hot(torch.tensor([[3], [3]]), 5)
    mixed.reset()
    alone.reset()
    # step 1: both move right; step 2: both reach (0, 2): the static env ends, as alone (+3,
    # terminated), while the dynamic one's goal switches to (0, 3) at step 2 (a move: -0.075)
    for t in (1, 2):
        m = mixed.step(TensorDict({"agents": {"action": right}}, [2]))["next"]
        s = alone.step(TensorDict({"agents": {"action": right[:1]}}, [1]))["next"]
        for key in [("agents", "reward"), ("agents", "position"), "terminated", "done"]:
            assert torch.equal(m[key][:1], s[key]), (t, key)
        assert torch.equal(m[:1]["agents", "observation"], s["agents", "observation"])
    assert m["terminated"].tolist() == [[True], [False]]
    assert m["agents", "reward"][:, 0, 0].tolist() == pytest.approx([3.0, -0.075])
    assert m["agents", "goal"].tolist() == [[[0, 2]], [[0, 3]]]


@pytest.mark.parametrize("backend", BACKENDS)
def test_static_instances_of_a_mixture_play_exactly_as_alone(backend):
    """Every static instance of a mixed batch gives the same episode (observations, rewards,
    flags, goals) as the same instance alone, without switch keys, under the same actions."""
    mix = InstanceMixture(
        [InstanceGenerator(10, 3, 3), InstanceGenerator(12, 3, 3, dynamic=True, switch_step=3)],
        seed=4,
    )
    batch = mix.sample(8)
    static = (batch["switch_step"] == 0).nonzero().squeeze(-1).tolist()
    assert 0 < len(static) < 8
    B, T = 8, 24
    gen = torch.Generator().manual_seed(0)
    actions = torch.randint(0, 5, (T, B, 3), generator=gen)
    mixed = MAiFEnv(instances=batch, batch_size=[B], backend=backend, max_steps=T)
    mixed.reset()
    outs = []
    running = torch.ones(B, dtype=torch.bool)
    for t in range(T):
        step = TensorDict(
            {
                "agents": {"action": torch.nn.functional.one_hot(actions[t], 5)},
                "_step": running[:, None],
            },
            [B],
        )
        out = mixed.step(step)["next"]
        outs.append(out)
        running = running & ~out["done"].squeeze(-1)
    for i in static:
        # alone: the 10x10 instance itself, without switch keys and without the padding
        inst = batch[i : i + 1].exclude("goals_switch", "switch_step")
        assert inst["grid"][:, 10:].all() and inst["grid"][:, :, 10:].all()
        inst.set("grid", inst["grid"][:, :10, :10].clone())
        alone = MAiFEnv(instances=inst, backend=backend, max_steps=T)
        alone.reset()
        for t in range(T):
            a = torch.nn.functional.one_hot(actions[t, i : i + 1], 5)
            s = alone.step(TensorDict({"agents": {"action": a}}, [1]))["next"]
            m = outs[t][i : i + 1]
            for key in [
                ("agents", "observation"),
                ("agents", "relative_position"),
                ("agents", "mean_action"),
                ("agents", "reward"),
                ("agents", "position"),
                ("agents", "goal"),
                ("agents", "goal_distance"),
                "formation_deviation",
                "done",
                "terminated",
                "truncated",
            ]:
                assert torch.equal(m[key], s[key]), (i, t, key)
            if bool(s["done"]):
                break
