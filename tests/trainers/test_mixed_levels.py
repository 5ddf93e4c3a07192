"""Mixed curriculum levels (issue 15): a ``LevelConfig`` with several map sizes, layouts or a
share of dynamic formations is an ``InstanceMixture`` for the collectors, the periodic
evaluation and the curriculum; a plain level is today's ``InstanceGenerator``, bit for bit."""

from __future__ import annotations

import csv
import logging

import pytest
import torch

from maif.cli import main
from maif.envs import InstanceGenerator, InstanceMixture
from maif.envs.mixture import component_seed
from maif.trainers import MFCEQTrainer, load_config
from maif.trainers.builders import make_collector, make_env, make_generator
from maif.trainers.checkpoint import read_checkpoint
from maif.trainers.config import CollectorConfig, EnvConfig, LevelConfig
from maif.trainers.curriculum import Curriculum

MIXED = "[{map_size:[12,16],num_agents:3,layout:[paper,scattered],dynamic:0.5,switch_step:8}]"


@pytest.mark.parametrize("layout", ["paper", "scattered"])
def test_a_plain_level_is_todays_generator_bit_for_bit(layout):
    env = EnvConfig(formation_size=3, density=0.15)
    gen = make_generator(env, 16, 4, seed=11, layout=layout)
    assert isinstance(gen, InstanceGenerator) and not gen.dynamic
    # what make_generator built before mixtures existed
    before = InstanceGenerator(
        map_size=16,
        formation_size=3 if layout == "paper" else None,
        num_agents=4,
        density=0.15,
        seed=11,
        layout=layout,
    )
    for n in (5, 3):
        assert (gen.sample(n, num_agents=4) == before.sample(n, num_agents=4)).all()
    # and through make_env: the env's first reset plays the same instances
    cfg = EnvConfig(formation_size=3, density=0.15, num_envs=2)
    td = make_env(cfg, 16, 4, seed=11, layout=layout).reset()
    again = InstanceGenerator(
        16, 3 if layout == "paper" else None, 4, density=0.15, seed=11, layout=layout
    ).sample(2, num_agents=4)
    assert torch.equal(td["agents", "position"], again["starts"])
    assert torch.equal(td["agents", "goal"], again["goals"])
    # a one-element list is the same plain level
    assert LevelConfig([16], 4, [layout]).plain
    listed = make_generator(env, [16], 4, 11, [layout])
    before.manual_seed(11)
    assert isinstance(listed, InstanceGenerator) and (listed.sample(3) == before.sample(3)).all()


def test_level_components_and_weights():
    level = LevelConfig([32, 48], 16, ["paper", "scattered"], dynamic=0.25)
    assert not level.plain and level.max_map_size == 48
    assert level.map_sizes == (32, 48) and level.layouts == ("paper", "scattered")
    # 4 pairs of weight 1/4, each split 3/4 static : 1/4 dynamic
    assert level.components() == [
        (32, "paper", False, 0.1875),
        (32, "paper", True, 0.0625),
        (32, "scattered", False, 0.1875),
        (32, "scattered", True, 0.0625),
        (48, "paper", False, 0.1875),
        (48, "paper", True, 0.0625),
        (48, "scattered", False, 0.1875),
        (48, "scattered", True, 0.0625),
    ]
    assert LevelConfig(32, 10, dynamic=1.0).components() == [(32, "paper", True, 1.0)]
    assert LevelConfig([32, 48], 10).components() == [
        (32, "paper", False, 0.5),
        (48, "paper", False, 0.5),
    ]


def test_make_generator_builds_the_mixture():
    env = EnvConfig(formation_size=3)
    mix = make_generator(env, [12, 16], 3, seed=5, layout=["paper", "scattered"], dynamic=0.5)
    assert isinstance(mix, InstanceMixture)
    assert mix.max_map_size == 16 and mix.dynamic and mix.num_agents == 3
    assert mix.weights.tolist() == [0.125] * 8
    seen = [
        (g.map_size, g.layout, g.formation_size, g.dynamic, g.switch_step) for g in mix.generators
    ]
    assert seen == [
        (12, "paper", 3, False, 30),
        (12, "paper", 3, True, 30),
        (12, "scattered", None, False, 30),
        (12, "scattered", None, True, 30),
        (16, "paper", 3, False, 30),
        (16, "paper", 3, True, 30),
        (16, "scattered", None, False, 30),
        (16, "scattered", None, True, 30),
    ]
    assert [g.seed for g in mix.generators] == [component_seed(5, k) for k in range(8)]
    td = mix.sample(64)
    assert td["grid"].shape == (64, 16, 16)
    dyn = td["switch_step"] == 30
    assert ((td["switch_step"] == 0) | dyn).all() and 0 < int(dyn.sum()) < 64
    assert (make_generator(env, [12, 16], 3, 5, ["paper", "scattered"], 0.5).sample(64) == td).all()
    # dynamic = 1 on one (map_size, layout) pair is one dynamic generator, with the level's seed
    one = make_generator(env, 12, 3, seed=5, dynamic=1.0, switch_step=9)
    assert isinstance(one, InstanceGenerator) and one.dynamic and one.switch_step == 9
    ref = InstanceGenerator(12, 3, 3, dynamic=True, switch_step=9, seed=5)
    assert (one.sample(4) == ref.sample(4)).all()


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"map_size": []}, r"map_size must be one value or a non-empty list, got \[\]"),
        ({"map_size": [12, 12]}, r"map_size lists 12 more than once"),
        ({"map_size": [12, 0]}, r"map_size must be ints >= 1 .* got 0"),
        ({"map_size": "12"}, r"map_size must be ints >= 1 .* got '12'"),
        ({"layout": []}, r"layout must be one value or a non-empty list"),
        ({"layout": ["paper", "paper"]}, r"layout lists paper more than once"),
        ({"layout": ["paper", "corners"]}, r"layout must be one of paper, scattered, got 'corn"),
        ({"dynamic": 1.5}, r"dynamic is the share .* in \[0, 1\]; got 1.5"),
        ({"dynamic": -0.1}, r"dynamic is the share"),
        ({"switch_step": 0}, r"switch_step must be an int >= 1, got 0"),
    ],
)
def test_bad_levels_are_refused(kwargs, match):
    base = {"map_size": 12, "num_agents": 3}
    with pytest.raises(ValueError, match=match):
        LevelConfig(**{**base, **kwargs})
    with pytest.raises(ValueError, match=match):  # the builders check the same fields
        make_generator(EnvConfig(formation_size=3), **{**base, "seed": 0, **kwargs})


def test_the_cli_override_syntax_and_a_bad_level():
    levels = (
        "curriculum.levels=[{map_size:[32,48],num_agents:16,layout:[paper,scattered],dynamic:0.25}]"
    )
    cfg = load_config(["experiment=smoke", levels])
    (level,) = cfg.curriculum.levels
    assert isinstance(level, LevelConfig)
    assert (level.map_size, level.num_agents, level.layout, level.dynamic, level.switch_step) == (
        [32, 48],
        16,
        ["paper", "scattered"],
        0.25,
        30,
    )
    # the smoke preset's plain levels get the new fields' defaults
    plain = load_config(["experiment=smoke"]).curriculum.levels
    assert [(lv.map_size, lv.dynamic, lv.switch_step) for lv in plain] == [
        (12, 0.0, 30),
        (14, 0.0, 30),
    ]
    with pytest.raises(ValueError, match=r"curriculum.levels\[0\]: dynamic is the share"):
        load_config(
            ["experiment=smoke", "curriculum.levels=[{map_size:12,num_agents:3,dynamic:2}]"]
        )


def test_train_help_lists_the_level_keys(capsys):
    assert main(["train", "--help"]) == 0
    out = capsys.readouterr().out
    assert "curriculum.levels entries (LevelConfig" in out
    for key in ("map_size=30", "num_agents=5", "layout=paper", "dynamic=0.0", "switch_step=30"):
        assert f"  {key} " in out
    assert "share of dynamic-formation instances" in out


def test_curriculum_of_mixed_levels(caplog):
    cur = Curriculum(
        [(12, 3), LevelConfig([12, 16], 3, ["paper", "scattered"], dynamic=0.25, switch_step=8)],
        threshold=0.5,
        window=1,
    )
    assert cur.levels == [(12, 3), (16, 3)] and cur.layouts == ["paper", ["paper", "scattered"]]
    assert cur.current == (12, 3) and cur.spec.plain
    ones = torch.ones(1, dtype=torch.bool)
    with caplog.at_level(logging.INFO, logger="maif.trainers.curriculum"):
        assert cur.record(terminated=ones, done=ones)
    expected = "map 12|16, 3 agents, layout paper|scattered, 25% dynamic (switch at t=8)"
    assert f"curriculum: promoted to level 1: {expected}" in caplog.text
    assert cur.current == (16, 3) and cur.layout == ["paper", "scattered"]
    assert cur.describe() == expected and cur.describe(0) == "map 12, 3 agents, layout paper"
    assert cur.spec.dynamic == 0.25 and cur.spec.switch_step == 8
    with pytest.raises(ValueError, match="curriculum level 1: map_size lists 12 more than once"):
        Curriculum([(12, 3), ([12, 12], 3)])
    # a LevelConfig changed after it was made is checked again
    bad = LevelConfig(12, 3)
    bad.dynamic = 3.0
    with pytest.raises(ValueError, match="curriculum level 0: dynamic is the share"):
        Curriculum([bad])


def test_make_env_on_a_mixed_level_steps():
    cfg = EnvConfig(formation_size=3, num_envs=4, max_steps=16)
    env = make_env(
        cfg, [12, 16], 3, seed=0, layout=["paper", "scattered"], dynamic=0.5, switch_step=3
    )
    base = env.base_env
    assert isinstance(base.generator, InstanceMixture)
    assert (base.H, base.W, base.dynamic, base.num_agents) == (16, 16, True, 3)
    td = env.rollout(5)
    assert td["agents", "observation"].shape == (4, 5, 3, 6, 9, 9)
    assert td["next", "agents", "reward"].shape == (4, 5, 3, 2)
    assert td["preference"].shape == (4, 5, 2)
    # the collectors go through make_env with the whole level (a bad one fails up front)
    with pytest.raises(ValueError, match="layout must be one of"):
        make_collector(cfg, CollectorConfig(), None, [12, 16], 3, 0, 16, layout=["corners"])


def test_training_on_a_mixed_level_checkpoints_and_resumes(tmp_path, monkeypatch):
    from maif.trainers import builders

    made = []  # every generator the trainer builds: the collectors' and the evaluation's
    real = builders.make_generator

    def recording(*args, **kwargs):
        gen = real(*args, **kwargs)
        made.append(gen)
        return gen

    monkeypatch.setattr(builders, "make_generator", recording)
    run = tmp_path / "run"
    argv = ["experiment=smoke", f"out_dir={run}", "progress=false", "eval.num_episodes=4"]
    levels = f"curriculum.levels={MIXED}"
    assert main(["train", *argv, levels, "max_iterations=2", "eval.every=2"]) == 0
    state = read_checkpoint(run)
    assert state["counters"]["iteration"] == 2 and state["counters"]["frames"] == 128
    assert state["config"]["curriculum"]["levels"] == [
        {
            "map_size": [12, 16],
            "num_agents": 3,
            "layout": ["paper", "scattered"],
            "dynamic": 0.5,
            "switch_step": 8,
            "instances": [],
            "instances_share": 0.5,
        }
    ]
    # the collector's env and the evaluation sample the level's mixture (8 components)
    mixtures = [g for g in made if isinstance(g, InstanceMixture)]
    assert len(mixtures) >= 2 and all(len(g.generators) == 8 for g in mixtures)
    assert all(g.max_map_size == 16 and g.dynamic for g in mixtures)
    (eval_csv,) = run.glob("logs/*/scalars/eval/success_rate.csv")
    assert eval_csv.read_text().count("\n") == 1
    (map_csv,) = run.glob("logs/*/scalars/train/map_size.csv")
    with open(map_csv) as f:
        assert [float(row[1]) for row in csv.reader(f)] == [16.0, 16.0]  # the largest map
    # resume= continues the run on the same mixed level
    assert main(["train", f"resume={run}", "max_iterations=3", "progress=false"]) == 0
    state = read_checkpoint(run)
    assert state["counters"]["iteration"] == 3 and state["counters"]["frames"] == 192
    assert state["config"]["curriculum"]["levels"][0]["map_size"] == [12, 16]


def test_the_trainer_hands_the_level_to_its_collector_factory(tmp_path):
    cfg = load_config(
        ["experiment=smoke", f"out_dir={tmp_path}", "progress=false", f"curriculum.levels={MIXED}"]
    )
    cfg.collector.total_frames, cfg.eval.every = 64, 0
    seen = []

    def factory(policy, map_size, num_agents, seed, total_frames):
        seen.append((map_size, num_agents))
        collector = trainer._default_collector(policy, map_size, num_agents, seed, total_frames)
        gen = collector.env.base_env.generator
        seen.append((type(gen).__name__, gen.max_map_size, gen.dynamic))
        return collector

    trainer = MFCEQTrainer(cfg, collector_factory=factory)
    data = []
    trainer.register_hook("post_collect", lambda t, batch: data.append(batch))
    trainer.train()
    assert seen == [([12, 16], 3), ("InstanceMixture", 16, True)]
    assert len(data) == 1 and data[0]["agents", "observation"].shape == (64, 3, 6, 9, 9)


def test_evaluation_scores_dynamic_instances_on_their_switched_goals(tmp_path, monkeypatch):
    """Paths that reach the first goals at t = 1 and stay: a success for the static instances
    of the mixture, a failure for the dynamic ones (their goals switch at t = 8)."""
    import maif.trainers.trainer as trainer_module

    cfg = load_config(
        ["experiment=smoke", f"out_dir={tmp_path}", "progress=false", f"curriculum.levels={MIXED}"]
    )
    cfg.eval.num_episodes = 16
    trainer = MFCEQTrainer(cfg)
    seen = {}

    def to_first_goals(net, insts, **kwargs):
        seen["insts"] = insts
        T = 20
        paths = insts["goals"][:, :, None].expand(-1, -1, T + 1, -1).clone()
        paths[:, :, 0] = insts["starts"]
        n = insts.shape[0]
        return {"paths": paths, "success": torch.ones(n, dtype=torch.bool)}

    monkeypatch.setattr(trainer_module, "greedy_rollout", to_first_goals)
    metrics = trainer.evaluate()
    static = seen["insts"]["switch_step"] == 0
    assert 0 < int(static.sum()) < 16 and seen["insts"]["grid"].shape[-1] == 16
    assert metrics["eval/success_rate"] == float(static.double().mean())
    assert metrics["eval/makespan"] == 1.0


def test_a_level_draws_a_share_of_a_team_from_its_instance_sets(tmp_path, monkeypatch, capsys):
    from maif.data import save_instances
    from maif.envs import InstancePool
    from maif.trainers import builders

    env = EnvConfig(formation_size=3)
    save_instances(InstanceGenerator(12, 3, 3, seed=1).sample(5), tmp_path / "m3")
    save_instances(InstanceGenerator(12, 3, 4, seed=2).sample(5), tmp_path / "m4")
    save_instances(InstanceGenerator(20, 3, 3, seed=3).sample(2), tmp_path / "big")
    sets = [str(tmp_path / "m3"), str(tmp_path / "m4")]
    level = LevelConfig([12, 16], [3, 4], instances=sets, instances_share=0.4)
    assert "40% from 2 instance set(s)" in level.describe() and not level.plain
    builders.check_instance_sets(level)
    # the 3-agent team: the two generated maps share 0.6, its one set 0.4
    gen = make_generator(env, [12, 16], 3, 0, instances=sets, instances_share=0.4)
    assert isinstance(gen.generators[-1], InstancePool) and gen.generators[-1].num_agents == 3
    assert [round(float(w), 6) for w in gen.weights] == [0.3, 0.3, 0.4]
    # a plain level with a set is a mixture; its set's instances are drawn
    one = make_generator(env, 12, 4, 0, instances=sets, instances_share=1.0)
    assert one.weights.tolist() == [0.0, 1.0] and one.sample(3)["starts"].shape == (3, 4, 2)
    # the checks name the set
    with pytest.raises(ValueError, match="m4 holds instances of 4 agents.*team sizes are \\[3\\]"):
        builders.check_instance_sets(LevelConfig(12, 3, instances=sets))
    with pytest.raises(ValueError, match="big has 20x20 maps, larger .* map_size 16"):
        make_generator(env, [12, 16], 3, 0, instances=[str(tmp_path / "big")])
    with pytest.raises(ValueError, match="instances_share .* in \\(0, 1\\]"):
        LevelConfig(12, 3, instances=sets, instances_share=0.0)
    with pytest.raises(ValueError, match="more than once"):
        LevelConfig(12, 3, instances=[sets[0], sets[0]])
    # the trainer: a bad set fails before any collector runs; a good one trains and resumes
    run = tmp_path / "run"
    argv = ["experiment=smoke", f"out_dir={run}", "progress=false", "eval.num_episodes=0"]
    bad = f"curriculum.levels=[{{map_size:12,num_agents:3,instances:[{sets[1]}]}}]"
    assert main(["train", *argv, bad, "max_iterations=1"]) == 2
    err = capsys.readouterr().err
    assert "curriculum level 0: curriculum instance set" in err
    assert "m4 holds instances of 4 agents" in err and not (run / "checkpoints").exists()
    made = []
    real = builders.make_generator

    def recording(*args, **kwargs):
        made.append(real(*args, **kwargs))
        return made[-1]

    monkeypatch.setattr(builders, "make_generator", recording)
    good = f"curriculum.levels=[{{map_size:12,num_agents:3,instances:[{sets[0]}]}}]"
    assert main(["train", *argv, good, "max_iterations=2"]) == 0
    assert any(
        isinstance(g, InstanceMixture) and isinstance(g.generators[-1], InstancePool) for g in made
    )
    assert main(["train", *argv, good, "max_iterations=3", f"resume={run}"]) == 0
    assert read_checkpoint(run)["counters"]["iteration"] == 3
