"""Curriculum levels with several team sizes (issue 15): ``num_agents`` a list is one collector
and one replay buffer per team size, batches taken in turn, each update on the buffer of the
batch just collected, so no team size is forgotten while another trains."""

from __future__ import annotations

import csv

import pytest
import torch

from maif.cli import main
from maif.trainers import MFCEQTrainer, load_config
from maif.trainers.builders import make_generator
from maif.trainers.checkpoint import read_checkpoint
from maif.trainers.config import EnvConfig, LevelConfig
from maif.trainers.curriculum import Curriculum

TEAMS = "[{map_size:12,num_agents:[3,4],layout:[paper,scattered]}]"


def _config(tmp_path, *overrides):
    return load_config(["experiment=smoke", f"out_dir={tmp_path}", "progress=false", *overrides])


def test_a_level_of_team_sizes():
    level = LevelConfig(32, [10, 20, 30], layout=["paper", "scattered"])
    assert level.team_sizes == (10, 20, 30) and not level.plain
    assert level.describe() == "map 32, 10|20|30 agents, layout paper|scattered"
    # every team size samples the same components
    assert level.components() == LevelConfig(32, 10, ["paper", "scattered"]).components()
    assert LevelConfig(32, [10]).plain and LevelConfig(32, [10]).team_sizes == (10,)
    cur = Curriculum([(12, 3), LevelConfig(12, [3, 5])])
    assert cur.levels == [(12, 3), (12, 5)]  # the largest team size, as the largest map


@pytest.mark.parametrize(
    "num_agents, match",
    [
        ([], r"num_agents must be one value or a non-empty list, got \[\]"),
        ([3, 3], r"num_agents lists 3 more than once"),
        ([3, 0], r"num_agents must be ints >= 1 .* got 0"),
        ([3, 2.5], r"num_agents must be ints >= 1 .* got 2.5"),
        (True, r"num_agents must be ints >= 1 .* got True"),
    ],
)
def test_bad_team_sizes_are_refused(num_agents, match):
    with pytest.raises(ValueError, match=match):
        LevelConfig(12, num_agents)
    with pytest.raises(ValueError, match=rf"curriculum level 0: {match}"):
        Curriculum([_Level(num_agents)])


class _Level:  # a level given as an object with the fields (as an OmegaConf node is)
    def __init__(self, num_agents):
        self.map_size, self.num_agents = 12, num_agents


def test_a_generator_samples_one_team_size():
    with pytest.raises(ValueError, match=r"a generator samples one team size, got num_agents="):
        make_generator(EnvConfig(formation_size=3), 12, [3, 4], seed=0)
    # a one-element list is that team size
    gen = make_generator(EnvConfig(formation_size=3), 12, [3], seed=0)
    assert gen.sample(2)["starts"].shape == (2, 3, 2)


def test_the_cli_override_and_the_checkpointed_config(tmp_path):
    cfg = _config(tmp_path, f"curriculum.levels={TEAMS}")
    (level,) = cfg.curriculum.levels
    assert level.num_agents == [3, 4] and level.team_sizes == (3, 4)
    with pytest.raises(ValueError, match=r"curriculum.levels\[0\]: num_agents lists 3 more"):
        _config(tmp_path, "curriculum.levels=[{map_size:12,num_agents:[3,3]}]")


def test_training_takes_the_team_sizes_in_turn_with_a_buffer_each(tmp_path):
    cfg = _config(tmp_path, f"curriculum.levels={TEAMS}", "eval.every=0")
    cfg.collector.total_frames = 64 * 5
    built, batches, sampled = [], [], []

    def factory(policy, map_size, num_agents, seed, total_frames):
        built.append((map_size, num_agents, seed))
        return trainer._default_collector(policy, map_size, num_agents, seed, total_frames)

    trainer = MFCEQTrainer(cfg, collector_factory=factory)
    first = trainer.replay_buffer
    trainer.register_hook("post_collect", lambda t, b: batches.append(b["agents"].shape[-1]))
    trainer.register_hook(
        "post_update", lambda t, out: sampled.append(t.replay_buffer[:1]["agents"].shape[-1])
    )
    trainer.train()
    # one collector per team size, seeded apart; their batches in turn
    assert [(m, n) for m, n, _ in built] == [(12, 3), (12, 4)]
    assert built[1][2] != built[0][2]
    assert batches == [3, 4, 3, 4, 3]
    # a buffer per team size (the first one the trainer was built with), 64 frames per batch
    assert sorted(trainer.replay_buffers) == [3, 4] and trainer.replay_buffers[3] is first
    assert len(trainer.replay_buffers[3]) == 3 * 64 and len(trainer.replay_buffers[4]) == 2 * 64
    for M, buffer in trainer.replay_buffers.items():
        assert buffer[:]["agents", "observation"].shape[1] == M
    # each update samples the buffer of the batch just collected (2 updates per batch)
    assert sampled == [3, 3, 4, 4, 3, 3, 4, 4, 3, 3]
    (agents_csv,) = tmp_path.glob("logs/*/scalars/train/num_agents.csv")
    with open(agents_csv) as f:
        assert [float(row[1]) for row in csv.reader(f)] == [3.0, 4.0, 3.0, 4.0, 3.0]


def test_evaluation_splits_its_episodes_between_the_team_sizes(tmp_path, monkeypatch):
    import maif.trainers.trainer as trainer_module

    cfg = _config(tmp_path, f"curriculum.levels={TEAMS}")
    cfg.eval.num_episodes = 5
    trainer = MFCEQTrainer(cfg)
    seen = []

    def at_goals_if_three(net, insts, **kwargs):  # 3-agent teams solved, 4-agent ones not
        seen.append(tuple(insts["starts"].shape[:2]))
        M = insts["starts"].shape[1]
        end = insts["goals"] if M == 3 else insts["starts"]
        paths = torch.stack([insts["starts"], end], 2)
        return {"paths": paths, "success": torch.full((len(insts),), M == 3)}

    monkeypatch.setattr(trainer_module, "greedy_rollout", at_goals_if_three)
    metrics = trainer.evaluate()
    assert seen == [(3, 3), (2, 4)]  # 5 episodes: the first size gets the remainder
    assert metrics["eval/success_rate"] == pytest.approx(3 / 5)
    assert metrics["eval/success_rate_M3"] == 1.0 and metrics["eval/success_rate_M4"] == 0.0


def test_a_promotion_keeps_the_buffers_of_the_next_levels_team_sizes(tmp_path):
    levels = "[{map_size:12,num_agents:[3,4]},{map_size:12,num_agents:4}]"
    cfg = _config(tmp_path, f"curriculum.levels={levels}", "eval.every=0")
    cfg.collector.total_frames = 64 * 4
    trainer = MFCEQTrainer(cfg)
    seen = []

    def promote_after_two(t, stats):
        seen.append((t.curriculum.level, sorted(t.replay_buffers)))
        if t.iteration == 2:
            t.curriculum._promote()

    trainer.register_hook("post_iteration", promote_after_two)
    # the loop rebuilds the collectors only when _iteration reports a promotion
    real = trainer._iteration
    trainer._iteration = lambda *a: real(*a) or trainer.iteration == 2
    four = []
    trainer.register_hook(
        "post_collect", lambda t, b: four.append(len(t.replay_buffers.get(4, [])))
    )
    trainer.train()
    assert seen == [(0, [3]), (0, [3, 4]), (1, [4]), (1, [4])]
    # the 4-agent buffer lives on across the promotion: 64 frames more per batch
    assert four == [0, 64, 128, 192]


def test_buffers_of_each_team_size_are_checkpointed_and_resumed(tmp_path):
    run = tmp_path / "run"
    argv = [
        "experiment=smoke",
        f"out_dir={run}",
        "progress=false",
        "eval.every=0",
        "buffer.checkpoint=true",
        f"curriculum.levels={TEAMS}",
    ]
    assert main(["train", *argv, "max_iterations=3"]) == 0
    folder = run / "checkpoints" / "last.pt.buffer"
    assert sorted(p.name for p in folder.iterdir()) == ["agents_3", "agents_4"]
    state = read_checkpoint(run)
    assert state["config"]["curriculum"]["levels"][0]["num_agents"] == [3, 4]
    cfg = load_config(argv + ["max_iterations=5"])
    trainer = MFCEQTrainer(cfg)
    trainer.load(run / "checkpoints" / "last.pt")
    assert {M: len(b) for M, b in trainer.replay_buffers.items()} == {3: 128, 4: 64}
    assert trainer.replay_buffers[4][:]["agents", "observation"].shape[1] == 4
    # 3 batches (3, 4, 3): the resumed run goes on with the next team size, with both buffers
    assert state["counters"]["last_team_size"] == 3
    assert main(["train", f"resume={run}", "max_iterations=4", "progress=false"]) == 0
    state = read_checkpoint(run)
    assert state["counters"]["frames"] == 4 * 64 and state["counters"]["last_team_size"] == 4
    trainer = MFCEQTrainer(cfg)
    trainer.load(run / "checkpoints" / "last.pt")
    assert {M: len(b) for M, b in trainer.replay_buffers.items()} == {3: 128, 4: 128}


def test_evaluation_of_both_layouts_reports_each(tmp_path, monkeypatch):
    import maif.trainers.trainer as trainer_module

    cfg = _config(tmp_path, f"curriculum.levels={TEAMS}")
    cfg.eval.num_episodes = 16
    trainer = MFCEQTrainer(cfg)

    def paper_solved(net, insts, **kwargs):  # teams that start in formation reach their goals
        offsets = insts["goals"] - insts["starts"]
        paper = (offsets == offsets[:, :1]).all(-1).all(-1)
        end = torch.where(paper[:, None, None], insts["goals"], insts["starts"])
        return {"paths": torch.stack([insts["starts"], end], 2), "success": paper}

    monkeypatch.setattr(trainer_module, "greedy_rollout", paper_solved)
    metrics = trainer.evaluate()
    assert metrics["eval/success_rate_paper"] == 1.0
    assert metrics["eval/success_rate_scattered"] == 0.0
    assert 0 < metrics["eval/success_rate"] < 1
    # a level of one layout logs no per-layout rates
    plain = MFCEQTrainer(
        _config(tmp_path / "plain", "curriculum.levels=[{map_size:12,num_agents:3}]")
    )
    monkeypatch.setattr(trainer_module, "greedy_rollout", paper_solved)
    assert not any("paper" in k for k in plain.evaluate())


def test_a_one_size_buffer_is_keyed_by_its_rows_on_a_level_of_several(tmp_path):
    run = tmp_path / "run"
    argv = ["experiment=smoke", f"out_dir={run}", "progress=false", "eval.every=0"]
    argv += ["buffer.checkpoint=true", "curriculum.levels=[{map_size:12,num_agents:4}]"]
    assert main(["train", *argv, "max_iterations=2"]) == 0
    cfg = load_config([*argv[:-1], f"curriculum.levels={TEAMS}"])
    trainer = MFCEQTrainer(cfg)
    trainer.load(run / "checkpoints" / "last.pt")
    assert {M: len(b) for M, b in trainer.replay_buffers.items()} == {4: 128}
