"""Demonstrations in the trainer: the demo buffer, batch mixing, pre-training, resume checks."""

from __future__ import annotations

import logging
import shutil
import warnings

import pytest
import torch
from tensordict import TensorDict

from maif.data.trajectories import TransitionWriter
from maif.envs import InstanceGenerator, MAiFEnv, PreferenceTransform
from maif.trainers import MFCEQTrainer, load_config
from maif.trainers.config import DemoConfig
from maif.trainers.demos import (
    DemoReplay,
    dataset_fingerprint,
    demo_count,
    mix_batches,
    ratio_schedule,
)

pytestmark = pytest.mark.filterwarnings("ignore:No target network updater")


def smoke(tmp_path, *extra):
    return load_config(
        ["experiment=smoke", f"out_dir={tmp_path / 'run'}", "progress=false", *extra]
    )


def keys_of(cfg) -> list:
    return MFCEQTrainer(cfg)._transition_keys()


def write_demo_set(path, keys, *, num_agents=3, steps=6, seed=0, map_size=12):
    """Collected rows of a random policy, flagged as demonstrations (a stand-in demo set)."""
    from torchrl.envs import TransformedEnv

    env = TransformedEnv(
        MAiFEnv(
            generator=InstanceGenerator(map_size, 3, num_agents, seed=seed),
            batch_size=[4],
            max_steps=32,
        ),
        PreferenceTransform(lam=0.5),
    )
    rows = env.rollout(steps, break_when_any_done=False).reshape(-1)
    rows = rows.select(*keys, strict=True)
    rows["demo"] = torch.ones(rows.shape[0], 1, dtype=torch.bool)
    TransitionWriter(path).write(rows)
    return rows.shape[0]


# ----------------------------------------------------------------------------- helpers


def test_demo_count_is_an_unbiased_stochastic_rounding():
    g = torch.Generator().manual_seed(0)
    counts = [demo_count(0.3, 10, g) for _ in range(2000)]
    assert set(counts) == {3}
    counts = [demo_count(0.25, 6, g) for _ in range(4000)]  # 1.5 rows on average
    assert set(counts) == {1, 2}
    assert abs(sum(counts) / len(counts) - 1.5) < 0.05


def test_ratio_schedule_decays_to_the_floor():
    s = ratio_schedule(DemoConfig(ratio=0.5, ratio_end=0.1, decay_updates=4))
    assert [round(s(t), 4) for t in (0, 2, 4, 100)] == [0.5, 0.3, 0.1, 0.1]
    assert ratio_schedule(DemoConfig(ratio=0.25))(10_000) == 0.25  # no floor: constant
    with pytest.raises(ValueError, match=r"demo.ratio_end must lie in \[0, 1\]"):
        ratio_schedule(DemoConfig(ratio=0.5, ratio_end=1.5))
    with pytest.raises(ValueError, match="unknown schedule kind"):
        ratio_schedule(DemoConfig(ratio=0.5, ratio_end=0.1, decay_kind="step"))


def test_mix_batches_flags_rows_and_keeps_priority_entries():
    a = TensorDict(
        {"x": torch.zeros(3), "index": torch.arange(3), "priority_weight": 2 * torch.ones(3)}, [3]
    )
    d = TensorDict({"x": torch.ones(2), "extra": torch.ones(2)}, [2])
    out = mix_batches(a, d, ["x"])
    assert out["demo"].reshape(-1).tolist() == [False, False, False, True, True]
    assert out["priority_weight"].tolist() == [2, 2, 2, 1, 1]
    assert out["index"].tolist() == [0, 1, 2, -1, -1]
    assert "extra" not in out.keys()
    assert mix_batches(None, d, ["x"])["demo"].all()


# ----------------------------------------------------------------------------- DemoReplay


def test_demo_replay_groups_by_agent_count_and_logs(tmp_path, caplog):
    cfg = smoke(tmp_path)
    keys = keys_of(cfg)
    n3 = write_demo_set(tmp_path / "d3", keys, num_agents=3)
    n4 = write_demo_set(tmp_path / "d4", keys, num_agents=4, map_size=14)
    demos = DemoReplay([str(tmp_path / "d3"), str(tmp_path / "d4")], keys=keys, seed=0)
    assert demos.counts == {3: n3, 4: n4}
    with caplog.at_level(logging.INFO, logger="maif.trainers.demos"):
        assert demos.use_agents(4) == n4
    assert f"{n4} rows with 4 agents ({n3} rows of other agent counts skipped)" in caplog.text
    assert demos.sample(5)["agents"].batch_size == (5, 4)
    with caplog.at_level(logging.WARNING, logger="maif.trainers.demos"):
        assert demos.use_agents(5) == 0
    assert "no demonstration rows with 5 agents" in caplog.text
    with pytest.raises(ValueError, match="no demonstration rows with 5 agents to sample"):
        demos.sample(1)
    # a level of several team sizes switches every batch: each count's buffer is built once
    four = demos.use_agents(4) and demos.buffer
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="maif.trainers.demos"):
        assert demos.use_agents(3) == n3 and demos.use_agents(4) == n4
        assert demos.use_agents(5) == 0 and demos.use_agents(4) == n4
    assert demos.buffer is four and caplog.text.count("rows with") == 1  # only the new count 3


def test_demo_replay_rejects_bad_sets(tmp_path):
    cfg = smoke(tmp_path)
    keys = keys_of(cfg)
    with pytest.raises(ValueError, match="does not exist"):
        DemoReplay(str(tmp_path / "nope"), keys=keys)
    write_demo_set(tmp_path / "d", keys)
    with pytest.raises(ValueError, match=r"has no \('agents', 'goal_distance'\)"):
        DemoReplay(str(tmp_path / "d"), keys=[*keys, ("agents", "goal_distance")])
    rows = TensorDict.load_memmap(tmp_path / "d" / "shard_000000").to_tensordict()
    rows["demo"][0] = False
    TransitionWriter(tmp_path / "mixed").write(rows)
    with pytest.raises(ValueError, match="has rows with demo=False"):
        DemoReplay(str(tmp_path / "mixed"), keys=keys)
    with pytest.raises(ValueError, match="lists a directory twice"):
        DemoReplay([str(tmp_path / "d")] * 2, keys=keys)


def test_fingerprint_and_check_state(tmp_path):
    cfg = smoke(tmp_path)
    keys = keys_of(cfg)
    write_demo_set(tmp_path / "d", keys)
    demos = DemoReplay(str(tmp_path / "d"), keys=keys)
    state = demos.state_dict()
    DemoReplay(str(tmp_path / "d"), keys=keys).check_state(state)
    fp = dataset_fingerprint(tmp_path / "d")
    write_demo_set(tmp_path / "d", keys, seed=1)  # a second shard
    assert dataset_fingerprint(tmp_path / "d") != fp
    with pytest.raises(ValueError, match="'.*d' changed since the checkpoint was written"):
        DemoReplay(str(tmp_path / "d"), keys=keys).check_state(state)
    write_demo_set(tmp_path / "e", keys)
    with pytest.raises(ValueError, match="which the checkpoint was not trained with"):
        DemoReplay([str(tmp_path / "d"), str(tmp_path / "e")], keys=keys).check_state(
            {"fingerprints": {}, "rng": demos.generator.get_state()}
        )


# ----------------------------------------------------------------------------- the trainer


def test_trainer_pretrains_mixes_and_resumes(tmp_path):
    cfg = smoke(tmp_path)
    write_demo_set(tmp_path / "demos", keys_of(cfg))
    overrides = [
        f"demo.dataset={tmp_path / 'demos'}",
        "demo.pretrain_updates=5",
        "demo.ratio=0.5",
        "demo.ratio_end=0.25",
        "demo.decay_updates=4",
        "collector.total_frames=192",
        "eval.every=0",
    ]
    cfg = smoke(tmp_path, *overrides)
    trainer = MFCEQTrainer(cfg)
    fractions = []
    trainer.register_hook(
        "post_update", lambda t, out: fractions.append(float(out["demo_fraction"]))
    )
    trainer.train()
    B = cfg.buffer.batch_size
    assert fractions[:5] == [1.0] * 5  # pre-training: demonstrations only
    # online: 0.5 -> 0.25 of 16 rows (whole numbers: no stochastic rounding needed)
    assert fractions[5:9] == [8 / B, 7 / B, 6 / B, 5 / B] and set(fractions[9:]) == {4 / B}
    assert trainer.updates == len(fractions) and trainer.demos.pretrained == 5
    assert trainer.last_stats["train/loss_demo"] >= 0

    # resume: no second pre-training, same sets; a changed set is an error naming it
    cfg2 = smoke(tmp_path, *overrides[:-2], "collector.total_frames=256", "eval.every=0")
    resumed = MFCEQTrainer(cfg2)
    resumed.load(trainer.checkpoint_path)
    assert resumed.demos.pretrained == 5
    n = resumed.updates
    resumed.train()
    assert resumed.updates == n + cfg.optim.updates_per_batch  # one more batch of 64 frames
    write_demo_set(tmp_path / "demos", keys_of(cfg), seed=3)
    with pytest.raises(ValueError, match="demos' changed since the checkpoint"):
        MFCEQTrainer(cfg2).load(trainer.checkpoint_path)
    shutil.rmtree(tmp_path / "demos")
    with pytest.raises(ValueError, match="demos' does not exist"):
        MFCEQTrainer(cfg2)


def test_n_step_training_keeps_demo_rows_one_step(tmp_path):
    one_step_keys = keys_of(smoke(tmp_path))
    write_demo_set(tmp_path / "demos", one_step_keys)  # a one-step set, as maif demonstrate writes
    overrides = ["loss.n_step=3", f"demo.dataset={tmp_path / 'demos'}", "demo.ratio=0.5"]
    cfg = smoke(tmp_path, *overrides, "max_iterations=2", "eval.every=0")
    trainer = MFCEQTrainer(cfg)
    assert trainer._transition_keys() == [*one_step_keys, "steps_to_next_obs"]
    with warnings.catch_warnings():  # the mixed batches' collected share is no torchrl warning
        warnings.filterwarnings("error", "Got conflicting batch_sizes")
        trainer.train()
    assert trainer.updates > 0
    batch = trainer.demos.batch(trainer.replay_buffer, 16, online_updates=0)
    demo = batch["demo"].reshape(-1)
    assert bool(demo.any()) and bool((~demo).any())
    assert set(batch["steps_to_next_obs"][demo].tolist()) == {1}
    assert int(batch["steps_to_next_obs"].max()) <= 3
    # a set that has the step count keeps it; the key must be one of the kept keys
    rows = TensorDict.load_memmap(tmp_path / "demos" / "shard_000000").to_tensordict()
    rows["steps_to_next_obs"] = torch.full(rows.shape, 2)
    TransitionWriter(tmp_path / "two").write(rows)
    keys = [*one_step_keys, "steps_to_next_obs"]
    demos = DemoReplay(str(tmp_path / "two"), keys=keys, steps_key="steps_to_next_obs")
    demos.use_agents(3)
    assert set(demos.sample(8)["steps_to_next_obs"].tolist()) == {2}
    with pytest.raises(ValueError, match="steps_key 'k' must be one of keys"):
        DemoReplay(str(tmp_path / "two"), keys=keys, steps_key="k")


def test_pretraining_needs_demos_of_the_first_level(tmp_path):
    cfg = smoke(tmp_path)
    write_demo_set(tmp_path / "d4", keys_of(cfg), num_agents=4, map_size=14)
    cfg = smoke(tmp_path, f"demo.dataset={tmp_path / 'd4'}", "demo.pretrain_updates=2")
    with pytest.raises(ValueError, match="no rows with 3 agents"):
        MFCEQTrainer(cfg).train()


# ----------------------------------------------------------------------------- acceptance


@pytest.mark.slow
def test_cli_demonstrate_pretrain_resume_evaluate(tmp_path):
    """20 tiny instances -> SPP + SWARM demonstrations -> train with pre-training -> resume ->
    evaluate, all through the CLI."""
    import json

    from maif.cli import main

    inst, demos, run = tmp_path / "inst", tmp_path / "demos", tmp_path / "run"
    gen = ["--map-size", "12", "--formation-size", "3", "--agents", "3", "--num", "20"]
    assert main(["generate", *gen, "--seed", "5", "--out", str(inst)]) == 0
    argv = [f"instances={inst}", f"out={demos}", "solvers=swarm,spp", "experiment=smoke"]
    assert main(["demonstrate", *argv, "progress=false"]) == 0
    info = json.loads((demos / "demos.json").read_text())
    assert info["counts"]["instances_with_demo"] == 20
    train = ["experiment=smoke", f"out_dir={run}", "progress=false", "eval.every=0"]
    demo = [f"demo.dataset={demos}", "demo.pretrain_updates=6", "demo.ratio=0.5"]
    assert main(["train", *train, *demo, "collector.total_frames=128"]) == 0
    state = torch.load(run / "checkpoints" / "last.pt", weights_only=False)
    assert state["demo"]["pretrained"] == 6 and str(demos) in state["demo"]["fingerprints"]
    assert state["counters"]["updates"] == 6 + 2 * 2  # pre-training + 2 batches x 2 updates
    assert main(["train", f"resume={run}", "collector.total_frames=192"]) == 0
    state = torch.load(run / "checkpoints" / "last.pt", weights_only=False)
    assert state["counters"]["updates"] == 12 and state["demo"]["pretrained"] == 6
    out = tmp_path / "eval"
    ckpt = run / "checkpoints" / "last.pt"
    rc = main(
        [
            "evaluate",
            "solver=mfceq",
            f"solver.checkpoint={ckpt}",
            "solver.max_steps=32",
            f"instances={inst}",
            f"out={out}",
            "progress=false",
        ]
    )
    assert rc == 0
    summary = json.loads((out / "summary.json").read_text())
    assert 0.0 <= summary["success_rate"] <= 1.0
