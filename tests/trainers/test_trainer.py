"""The MFC-EQ trainer end to end on the smoke config."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import pytest
import torch

from maif.cli import main
from maif.data import load_instances, save_instances
from maif.data.trajectories import load_transitions
from maif.envs import InstanceGenerator
from maif.solvers.learned import load_policy_network
from maif.trainers import MFCEQTrainer, builders, greedy_rollout, load_config
from maif.trainers.checkpoint import read_checkpoint
from maif.trainers.curriculum import Curriculum
from tests.trainers.wandb_records import summarize_run


def smoke(tmp_path, *extra):
    return load_config(["experiment=smoke", f"out_dir={tmp_path}", "progress=false", *extra])


def scalars(out_dir: Path, name: str) -> list[float]:
    (path,) = out_dir.glob(f"logs/*/scalars/{name}.csv")
    with open(path) as f:
        return [float(row[1]) for row in csv.reader(f)]


@pytest.mark.slow
def test_smoke_training_loss_decreases_and_logs_csv(tmp_path):
    cfg = smoke(
        tmp_path,
        "collector.total_frames=2048",
        "optim.updates_per_batch=4",
        "loss.homotopy_updates=100000",
        "eval.every=0",
    )
    trainer = MFCEQTrainer(cfg).train()
    assert trainer.frames == 2048 and trainer.updates > 0
    loss = scalars(tmp_path, "train/l_a")
    k = max(len(loss) // 4, 1)
    assert sum(loss[-k:]) / k < sum(loss[:k]) / k
    assert (tmp_path / "checkpoints" / "last.pt").is_file()


def test_checkpoint_round_trip_gives_identical_outputs(tmp_path):
    cfg = smoke(tmp_path, "collector.total_frames=256", "eval.every=0")
    trainer = MFCEQTrainer(cfg).train()
    insts = InstanceGenerator(12, 3, 3, seed=5).sample(3)
    a = greedy_rollout(trainer.value_network, insts, max_steps=10)
    net, fov = load_policy_network(trainer.checkpoint_path)
    b = greedy_rollout(net, insts, max_steps=10)
    assert fov == 9 and torch.equal(a["paths"], b["paths"])
    # a fresh trainer restored from the checkpoint has the same parameters and counters
    other = MFCEQTrainer(smoke(tmp_path / "other", "eval.every=0"))
    other.load(trainer.checkpoint_path)
    assert other.frames == trainer.frames and other.updates == trainer.updates
    for (k, v), (k2, v2) in zip(
        trainer.loss.state_dict().items(), other.loss.state_dict().items(), strict=True
    ):
        assert k == k2 and torch.equal(v, v2)


def test_resume_after_interruption_continues_counters(tmp_path):
    run = tmp_path / "run"
    # the first run stops after 4 iterations, as if killed after its checkpoint
    assert (
        main(
            [
                "train",
                "experiment=smoke",
                f"out_dir={run}",
                "progress=false",
                "max_iterations=4",
                "eval.every=0",
            ]
        )
        == 0
    )
    first = read_checkpoint(run)["counters"]
    assert first["iteration"] == 4
    assert main(["train", f"resume={run}", "max_iterations=6", "progress=false"]) == 0
    second = read_checkpoint(run)["counters"]
    assert second["iteration"] == 6 and second["frames"] > first["frames"]
    assert second["updates"] > first["updates"]
    # overrides beside resume= use the grammar of a fresh run
    from maif.trainers.cli import _resume_config

    levels = "curriculum.levels=[{map_size:12,num_agents:3},{map_size:16,num_agents:4}]"
    cfg = _resume_config([f"resume={run}", levels, "optim.lr=0.01", "max_iterations=null"])
    assert [(lv.map_size, lv.num_agents) for lv in cfg.curriculum.levels] == [(12, 3), (16, 4)]
    assert cfg.optim.lr == 0.01 and cfg.max_iterations is None and cfg.experiment == "smoke"
    with pytest.raises(ValueError, match="unknown config key .optim.nope."):
        _resume_config([f"resume={run}", "optim.nope=1"])


def test_init_from_takes_the_weights_and_starts_a_fresh_run(tmp_path):
    first = MFCEQTrainer(smoke(tmp_path / "a", "collector.total_frames=256", "eval.every=0"))
    first.train()
    tuned = MFCEQTrainer(
        smoke(tmp_path / "b", f"init_from={tmp_path / 'a'}", "loss.gamma=0.9", "eval.every=0")
    )
    # online and target weights are the checkpoint's; counters, zeta and gamma are this run's
    assert tuned.frames == tuned.updates == tuned.iteration == 0
    for key, value in first.loss.state_dict().items():
        mine = tuned.loss.state_dict()[key]
        if key.split(".")[0].endswith("_params"):
            assert torch.equal(mine, value), key
    assert float(tuned.loss.state_dict()["_value_estimator.gamma"]) == pytest.approx(0.9)
    assert float(tuned.loss.zeta) == 0.0 != float(first.loss.zeta)
    for (k, v), v2 in zip(
        first.value_network.state_dict().items(),
        tuned.value_network.state_dict().values(),
        strict=True,
    ):
        assert torch.equal(v, v2), k
    # another model config is refused with the parameters that differ
    with pytest.raises(ValueError, match="init_from checkpoint .* another shape"):
        MFCEQTrainer(
            smoke(tmp_path / "c", f"init_from={tmp_path / 'a'}", "model.hidden=16", "eval.every=0")
        )


def test_init_optimizer_takes_adams_moments_with_this_runs_lr(tmp_path):
    first = MFCEQTrainer(smoke(tmp_path / "a", "collector.total_frames=256", "eval.every=0"))
    first.train()
    saved = first.optimizer.state_dict()
    extra = [f"init_from={tmp_path / 'a'}", "optim.lr=1e-5", "eval.every=0"]
    fresh = MFCEQTrainer(smoke(tmp_path / "b", *extra))
    assert not fresh.optimizer.state_dict()["state"]  # Adam afresh by default
    tuned = MFCEQTrainer(smoke(tmp_path / "c", *extra, "init_optimizer=true"))
    state = tuned.optimizer.state_dict()
    assert state["param_groups"][0]["lr"] == 1e-5 != saved["param_groups"][0]["lr"]
    assert state["state"].keys() == saved["state"].keys()
    for k, moments in saved["state"].items():
        for name, value in moments.items():
            assert torch.equal(state["state"][k][name], value), (k, name)
    assert tuned.frames == tuned.updates == 0  # still a fresh run
    # a checkpoint whose network lacks the stall input has no moments for it
    with pytest.raises(ValueError, match="init_optimizer=true, but .* no stall input"):
        MFCEQTrainer(smoke(tmp_path / "d", *extra, "init_optimizer=true", "model.still_steps=4"))


def test_resume_with_another_exploration_kind_restarts_its_schedule(tmp_path, caplog):
    run = tmp_path / "run"
    first = MFCEQTrainer(smoke(run, "collector.total_frames=128", "eval.every=0")).train()
    assert first.cfg.exploration.kind == "boltzmann"  # the smoke preset's
    other = MFCEQTrainer(smoke(tmp_path / "b", "exploration.kind=epsilon", "eval.every=0"))
    with caplog.at_level("INFO", logger="maif.trainers.trainer"):
        other.load(first.checkpoint_path)  # was a RuntimeError of load_state_dict
    assert other.frames == first.frames
    assert "exploration.kind boltzmann -> epsilon, its schedule starts afresh" in caplog.text


def test_corrupt_and_mismatched_checkpoints(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="corrupt or unreadable"):
        read_checkpoint(bad)
    with pytest.raises(ValueError, match="does not exist"):
        read_checkpoint(tmp_path / "missing.pt")
    trainer = MFCEQTrainer(smoke(tmp_path / "a", "collector.total_frames=64", "eval.every=0"))
    trainer.train()
    bigger = MFCEQTrainer(smoke(tmp_path / "b", "model.hidden=64", "eval.every=0"))
    with pytest.raises(ValueError, match="does not match"):
        bigger.load(trainer.checkpoint_path)
    assert main(["train", f"resume={tmp_path / 'nothing'}"]) == 2


def test_curriculum_promotion():
    cur = Curriculum([(10, 2), (12, 3), (14, 4)], threshold=0.5, window=4)
    done = torch.ones(3, dtype=torch.bool)
    assert not cur.record(terminated=torch.tensor([True, False, True]), done=done)
    assert cur.record(terminated=torch.tensor([True]), done=torch.tensor([True]))
    assert cur.level == 1 and len(cur.state_dict()["outcomes"]) == 0  # the window restarts
    # steps that did not end an episode are not counted
    assert not cur.record(
        terminated=torch.ones(8, dtype=torch.bool), done=torch.zeros(8, dtype=torch.bool)
    )
    assert cur.episodes == 4
    with pytest.raises(ValueError, match="threshold"):
        Curriculum([(10, 2)], threshold=2.0)
    assert not cur.record_eval(1.0)  # judged on the collected episodes


def test_curriculum_judged_on_greedy_evaluations():
    cur = Curriculum([(10, 2), (12, 3)], threshold=0.5, window=2, judge="eval")
    ones = torch.ones(4, dtype=torch.bool)
    assert not cur.record(terminated=ones, done=ones) and cur.level == 0
    assert not cur.record_eval(0.5)  # must exceed the threshold
    assert cur.record_eval(0.75) and cur.level == 1
    assert not cur.record_eval(1.0) and cur.level == 1  # the last level is kept
    with pytest.raises(ValueError, match="judge"):
        Curriculum([(10, 2)], judge="behaviour")


def test_trainer_promotes_on_an_evaluation(tmp_path):
    cfg = smoke(tmp_path, "curriculum.judge=eval", "eval.every=1", "collector.total_frames=256")
    trainer = MFCEQTrainer(cfg)
    trainer.evaluate = lambda: {"eval/success_rate": 1.0}  # a perfect greedy evaluation
    trainer.train()
    assert trainer.curriculum.level == 1 and trainer._collectors_built == 2


@pytest.mark.parametrize("beta", [None, 50.0])
def test_evaluation_runs_the_greedy_or_the_boltzmann_policy(tmp_path, monkeypatch, beta):
    import maif.trainers.trainer as trainer_module

    extra = [] if beta is None else [f"eval.beta={beta}"]
    trainer = MFCEQTrainer(smoke(tmp_path, "eval.num_episodes=2", *extra))
    trainer.iteration = 7
    seen = {}
    real = trainer_module.greedy_rollout

    def spy(*args, **kwargs):
        seen.update(kwargs)
        return real(*args, **kwargs)

    monkeypatch.setattr(trainer_module, "greedy_rollout", spy)
    assert 0.0 <= trainer.evaluate()["eval/success_rate"] <= 1.0
    assert seen["beta"] == beta and seen["seed"] == 7


class PromoteOnce(Curriculum):
    """Promotes at the first recorded batch: drives the trainer's promotion path."""

    def record(self, terminated, done):
        super().record(terminated, done)
        if self.level == 0:
            self.level = 1
            return True
        return False


def test_trainer_promotes_and_rebuilds_the_collector(tmp_path):
    cfg = smoke(tmp_path, "collector.total_frames=192", "eval.every=0")
    built = []

    def factory(policy, map_size, num_agents, seed, total_frames):
        built.append((map_size, num_agents, total_frames))
        return trainer._default_collector(policy, map_size, num_agents, seed, total_frames)

    trainer = MFCEQTrainer(
        cfg, curriculum=PromoteOnce([(12, 3), (14, 4)]), collector_factory=factory
    )
    trainer.train()
    assert built == [(12, 3, 192), (14, 4, 128)]
    assert read_checkpoint(trainer.checkpoint_path)["curriculum"]["level"] == 1
    # the buffer was emptied when M changed: it holds transitions of 4 agents only
    assert len(trainer.replay_buffer) == 128
    assert trainer.replay_buffer.sample(4)["agents", "action"].shape[-2] == 4
    assert scalars(tmp_path, "train/level")[-1] == 1.0


def test_curriculum_levels_carry_a_layout():
    cur = Curriculum([(10, 2), (12, 3, "scattered")], threshold=0.5, window=1)
    assert cur.layouts == ["paper", "scattered"] and cur.layout == "paper"
    assert cur.record(
        terminated=torch.ones(1, dtype=torch.bool), done=torch.ones(1, dtype=torch.bool)
    )
    assert cur.current == (12, 3) and cur.layout == "scattered"
    with pytest.raises(ValueError, match="level 1: layout must be one of paper, scattered"):
        Curriculum([(10, 2), (12, 3, "corners")])


def test_training_on_a_scattered_level(tmp_path, monkeypatch):
    from maif.trainers import builders

    levels = "[{map_size:12,num_agents:3},{map_size:12,num_agents:3,layout:scattered}]"
    cfg = smoke(tmp_path, f"curriculum.levels={levels}", "collector.total_frames=192")
    cfg.eval.every, cfg.eval.num_episodes = 3, 2
    assert [lv.layout for lv in cfg.curriculum.levels] == ["paper", "scattered"]
    made = []  # the layout of every generator the trainer builds (collectors and evaluation)
    make_generator = builders.make_generator

    def recording(env, map_size, num_agents, seed, layout="paper", **level):
        gen = make_generator(env, map_size, num_agents, seed, layout, **level)
        made.append((gen.layout, gen.formation_size))
        return gen

    monkeypatch.setattr(builders, "make_generator", recording)
    starts = []
    trainer = MFCEQTrainer(cfg, curriculum=PromoteOnce(cfg.curriculum.levels))
    trainer.register_hook("post_collect", lambda t, data: starts.append(data[0]))
    evals = []
    trainer.register_hook("post_eval", lambda t, metrics: evals.append(metrics))
    trainer.train()
    # level 0 (paper, f = 3) collected one batch, then the scattered level took over: its
    # collector and its greedy evaluation draw scattered instances, without a formation size
    assert made == [("paper", 3), ("scattered", None), ("scattered", None)]
    assert trainer.curriculum.layout == "scattered" and trainer.frames == 192
    assert trainer.updates > 0 and len(evals) == 1
    assert 0.0 <= evals[0]["eval/success_rate"] <= 1.0
    # the first step of each collector is a reset: the message (p^m - p^i, g^m - g^i) shows
    # the paper level's agents in formation (F(0) = 0), the scattered level's out of it
    rel = [first["agents", "relative_position"] for first in starts[:2]]
    assert (rel[0][..., :2] == rel[0][..., 2:]).all()
    assert (rel[1][..., :2] != rel[1][..., 2:]).any()


def test_preference_curriculum_bounds_the_stored_preferences_and_resumes(tmp_path):
    """lam ~ U[low, 1) with low = 0.8 * (1 - frames / 256); a resumed run continues the schedule."""
    from maif.envs import PreferenceTransform

    def low(frames):
        return 0.8 * max(1 - frames / 256, 0.0)

    def run(out_dir, total_frames, resume=None):
        cfg = smoke(
            out_dir,
            "env.preference_low=0.8",
            "env.preference_widen_frames=256",
            f"collector.total_frames={total_frames}",
            "eval.every=0",
        )
        trainer = MFCEQTrainer(cfg)
        if resume is not None:
            trainer.load(resume)
        starts, below = [], []

        def factory(policy, map_size, num_agents, seed, total):
            collector = trainer._default_collector(policy, map_size, num_agents, seed, total)
            pref = collector.env.transform
            assert isinstance(pref, PreferenceTransform)
            starts.append((pref.frames, round(pref.low, 6)))
            return collector

        def check(t, data):  # every lam of this batch was drawn at a bound >= low(t.frames)
            lam = data["preference"][:, 0]
            below.append(int((lam < low(t.frames) - 1e-6).sum()))

        trainer.collector_factory = factory
        trainer.register_hook("post_collect", check)
        return trainer.train(), starts, below

    first, starts, below = run(tmp_path / "a", 128)
    assert first.frames == 128 and starts == [(0, 0.8)] and below == [0, 0]
    lam = first.replay_buffer.storage[: len(first.replay_buffer)]["preference"][:, 0]
    assert len(lam) == 128 and lam.min() >= 0.4 - 1e-6  # low(128) = 0.4
    assert scalars(tmp_path / "a", "train/preference_low") == pytest.approx([0.6, 0.4])
    resumed, starts, below = run(tmp_path / "b", 256, resume=first.checkpoint_path)
    assert resumed.frames == 256 and starts == [(128, 0.4)] and below == [0, 0]
    assert scalars(tmp_path / "b", "train/preference_low") == pytest.approx([0.2, 0.0])


def test_hooks_and_dataset_round_trip(tmp_path):
    cfg = smoke(
        tmp_path,
        "collector.total_frames=128",
        "eval.every=0",
        f"buffer.write_dataset={tmp_path / 'data'}",
    )
    seen = []
    trainer = MFCEQTrainer(cfg)
    trainer.register_hook("post_iteration", lambda t, stats: seen.append(t.iteration))
    with pytest.raises(ValueError, match="unknown hook event"):
        trainer.register_hook("nope", print)
    trainer.train()
    assert seen == [1, 2]
    data = load_transitions(tmp_path / "data")
    assert data.shape[0] == 128 // 1 // 1 and data["next", "agents", "reward"].shape[-1] == 2
    # a second trainer pre-fills its buffer from the dataset
    cfg2 = smoke(tmp_path / "b", f"buffer.prefill_from={tmp_path / 'data'}", "eval.every=0")
    assert len(MFCEQTrainer(cfg2).replay_buffer) == 128


@pytest.mark.slow
def test_two_collector_processes(tmp_path):
    cfg = smoke(
        tmp_path,
        "collector.num_collectors=2",
        "collector.total_frames=256",
        "eval.every=0",
        "env.preference_low=0.8",  # each worker's curriculum counts both workers' frames
        "env.preference_widen_frames=256",
    )
    trainer = MFCEQTrainer(cfg)
    lows = []
    trainer.register_hook(
        "post_collect", lambda t, data: lows.append(float(data["preference"][:, 0].min()))
    )
    trainer.train()
    assert trainer.frames == 256 and trainer.updates > 0
    bounds = [0.8 * (1 - f / 256) for f in (64, 128, 192, 256)]
    assert all(lam >= low - 1e-6 for lam, low in zip(lows, bounds, strict=True)), lows


def _wandb_env():
    return {k: v for k, v in os.environ.items() if k.startswith("WANDB_") and k != "WANDB_SERVICE"}


@pytest.mark.slow
def test_wandb_two_runs_in_one_process_are_complete(tmp_path):
    wandb = pytest.importorskip("wandb")
    env_before = _wandb_env()
    runs = []
    for name in ("first", "second"):
        cfg = smoke(
            tmp_path / name,
            "logger=wandb",
            "collector.total_frames=128",
            "eval.every=2",
            "eval.gif_every=1",
        )
        MFCEQTrainer(cfg).train()
        assert wandb.run is None, "train() left its W&B run open"
        # WANDB_SERVICE is wandb's own pointer to its service process, kept for reuse
        assert _wandb_env() == env_before, "train() changed WANDB_* variables"
        found = list((tmp_path / name / "wandb").glob("offline-run-*"))
        assert len(found) == 1, list((tmp_path / name).rglob("*"))
        runs.append(found[0])
    assert runs[0] != runs[1]
    for run, name in zip(runs, ("first", "second"), strict=True):
        info = summarize_run(run)  # wandb-core keeps config and metrics in run-<id>.wandb
        assert info["exit_code"] == 0, "the run was not finished"
        assert info["config"]["out_dir"] == str(tmp_path / name)  # its own config
        assert {"eval/success_rate", "train/loss"} <= info["history_keys"]
        assert "HandleAbandonedError" not in (run / "logs" / "debug.log").read_text()
    assert list((tmp_path / "first" / "eval").glob("*.gif"))


@pytest.mark.slow
def test_wandb_run_finished_when_train_raises(tmp_path):
    wandb = pytest.importorskip("wandb")
    cfg = smoke(tmp_path, "logger=wandb", "collector.total_frames=128", "eval.every=0")
    trainer = MFCEQTrainer(cfg)

    def boom(trainer, payload):
        raise RuntimeError("boom")

    trainer.register_hook("post_update", boom)
    with pytest.raises(RuntimeError, match="boom"):
        trainer.train()
    assert wandb.run is None
    (run,) = (tmp_path / "wandb").glob("offline-run-*")
    info = summarize_run(run)
    assert info["exit_code"] == 1 and info["config"]["out_dir"] == str(tmp_path)


def test_evaluate_cli_with_a_checkpoint(tmp_path):
    trainer = MFCEQTrainer(smoke(tmp_path / "run", "collector.total_frames=64", "eval.every=0"))
    trainer.train()
    save_instances(
        InstanceGenerator(12, 3, 3, dynamic=True, switch_step=5, seed=1).sample(4), tmp_path / "set"
    )
    rc = main(
        [
            "evaluate",
            "solver=mfceq",
            f"solver.checkpoint={trainer.checkpoint_path}",
            "solver.preference=0.5",
            f"instances={tmp_path / 'set'}",
            f"out={tmp_path / 'out'}",
            "solver.max_steps=20",
        ]
    )
    assert rc == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert 0.0 <= summary["success_rate"] <= 1.0
    assert load_instances(tmp_path / "set").shape[0] == 4


def test_shaping_and_guided_exploration_in_the_trainer(tmp_path):
    from maif.envs import ShortestPathShaping
    from maif.modules import EpsilonGreedy
    from maif.trainers.builders import make_env

    cfg = smoke(
        tmp_path,
        "env.shaping=0.1",
        "exploration.kind=epsilon",
        "exploration.guide=0.5",
        "collector.total_frames=128",
        "eval.every=0",
    )
    env = make_env(cfg.env, 12, 3, seed=0, gamma=cfg.loss.gamma)
    assert isinstance(env.transform[-1], ShortestPathShaping) and env.transform[-1].kappa == 0.1
    trainer = MFCEQTrainer(cfg).train()
    assert isinstance(trainer.policy.module[-1], EpsilonGreedy)
    assert trainer.policy.module[-1].guide == 0.5 and trainer.updates > 0
    assert scalars(tmp_path, "train/exploration")[-1] < cfg.exploration.eps_init  # annealed
    preset = load_config(["experiment=default"])
    assert preset.env.shaping > 0 and preset.exploration.guide > 0


def test_learner_on_its_device_collectors_on_the_cpu(tmp_path):
    """The network, loss and updates live on ``device``; the envs, the collectors' policy and the
    collected batches on the CPU (torchrl's ``policy_device`` copies a CUDA learner there). A
    network that is not on ``device`` is refused, naming the parameter."""
    cfg = smoke(tmp_path, "eval.every=0")
    trainer = MFCEQTrainer(cfg)
    assert {p.device for p in trainer.loss.parameters()} == {torch.device("cpu")}
    map_size, num_agents = trainer.curriculum.current
    collector = builders.make_collector(
        cfg.env, cfg.collector, trainer.policy, map_size, num_agents, seed=0, total_frames=64
    )
    try:
        cpu = torch.device("cpu")
        assert (collector.env_device, collector.policy_device, collector.storing_device) == (
            cpu,
            cpu,
            cpu,
        )
        assert collector.policy is trainer.policy  # same device: shared, not copied
    finally:
        collector.shutdown()
    meta = builders.make_value_network(cfg.model, cfg.env.fov, device="meta")
    assert {p.device.type for p in meta.parameters()} == {"meta"}
    with pytest.raises(ValueError, match=r"device='cpu', but .* parameter '.+' is on meta"):
        MFCEQTrainer(cfg, value_network=meta)


def test_bad_config_overrides(tmp_path):
    with pytest.raises(ValueError, match="bad train config"):
        load_config(["experiment=nope"])
    with pytest.raises(ValueError, match="bad train config"):
        load_config(["optim.lr=fast"])
    with pytest.raises(ValueError, match="key=value"):
        load_config(["optim.lr"])


def test_replay_buffer_travels_with_the_checkpoint(tmp_path):
    cfg = smoke(
        tmp_path / "a", "collector.total_frames=128", "eval.every=0", "buffer.checkpoint=true"
    )
    trainer = MFCEQTrainer(cfg).train()
    n = len(trainer.replay_buffer)
    assert n == 128 and (tmp_path / "a" / "checkpoints" / "last.pt.buffer").is_dir()
    other = MFCEQTrainer(smoke(tmp_path / "b", "eval.every=0", "buffer.checkpoint=true"))
    other.load(trainer.checkpoint_path)
    assert len(other.replay_buffer) == n
    a = trainer.replay_buffer.storage[:n]["agents", "observation"]
    b = other.replay_buffer.storage[:n]["agents", "observation"]
    assert torch.equal(a, b)
