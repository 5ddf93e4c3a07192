"""Training with the stall counters: ``model.still_steps``, ``exploration.escape``, the
``init_from`` expansion, the solver and the demonstrations."""

from __future__ import annotations

import pytest
import torch

from maif.data import make_demonstrations
from maif.data.demonstrations import default_transition_keys
from maif.data.trajectories import load_transitions
from maif.envs import InstanceGenerator
from maif.modules.keys import STILL_KEY
from maif.solvers.learned import MFCEQSolver, load_policy_network
from maif.trainers import MFCEQTrainer, greedy_rollout, load_config
from maif.trainers.checkpoint import with_still_input
from maif.trainers.demos import DemoReplay


def smoke(out, *extra):
    return load_config(
        ["experiment=smoke", f"out_dir={out}", "progress=false", "eval.every=0", *extra]
    )


def test_init_from_adds_the_stall_input_and_keeps_the_policy(tmp_path):
    first = MFCEQTrainer(smoke(tmp_path / "a", "collector.total_frames=256")).train()
    grown = MFCEQTrainer(
        smoke(tmp_path / "b", f"init_from={tmp_path / 'a'}", "model.still_steps=4")
    )
    assert STILL_KEY in grown.value_network.in_keys
    insts = InstanceGenerator(12, 3, 3, seed=5).sample(4)
    a = greedy_rollout(first.value_network, insts, max_steps=12)
    b = greedy_rollout(grown.value_network, insts, max_steps=12)
    assert torch.equal(a["paths"], b["paths"])  # zero weights: the same greedy paths
    # the target network grew too, and the checkpoint itself is left as it was
    state = grown.loss.state_dict()
    key = "target_value_network_params.module.0.module.relative_position_encoder.conv.0.weight"
    assert state[key].shape[1] == 4 and state[key][:, 3].eq(0).all()
    with pytest.raises(ValueError, match="has no 'policy_network'"):
        with_still_input({"loss": {}})
    # a network with the stall input does not go back into one without it
    grown.save()
    with pytest.raises(ValueError, match="init_from checkpoint .* another shape"):
        MFCEQTrainer(smoke(tmp_path / "c", f"init_from={tmp_path / 'b'}"))


def test_training_with_the_escape_and_the_counters_then_solving(tmp_path):
    cfg = smoke(
        tmp_path / "run",
        "collector.total_frames=512",
        "model.still_steps=4",
        "exploration.escape=2",
        "exploration.escape_beta=1",
    )
    trainer = MFCEQTrainer(cfg).train()
    rows = trainer.replay_buffer[:8]
    assert rows[STILL_KEY].dtype == torch.int64 and ("next", *STILL_KEY) in rows.keys(True)
    net, _ = load_policy_network(trainer.checkpoint_path)
    assert STILL_KEY in net.in_keys
    solver = MFCEQSolver(checkpoint=trainer.checkpoint_path, max_steps=16, escape=2)
    plans = solver.solve_set(InstanceGenerator(12, 3, 3, seed=9).sample(3))
    assert len(plans) == 3 and {p.status for p in plans} <= {"solved", "failed"}


def test_demonstrations_carry_the_counters_a_network_reads(tmp_path):
    cfg = smoke(tmp_path / "run", "model.still_steps=4")
    keys = default_transition_keys(cfg)
    assert STILL_KEY in keys and ("next", *STILL_KEY) in keys
    inst = InstanceGenerator(12, 3, 3, seed=1).sample(3)
    make_demonstrations(inst, tmp_path / "still", solvers=["swarm"], keys=keys, preferences=[0.5])
    rows = load_transitions(tmp_path / "still")
    # a planner's plan never collides: a wait adds one to the count, a move sets it to 0
    wait = rows["agents", "action"].argmax(-1).eq(4)
    before, after = rows[STILL_KEY].squeeze(-1), rows["next", *STILL_KEY].squeeze(-1)
    assert torch.equal(after, torch.where(wait, before + 1, torch.zeros_like(before)))
    assert wait.any() and (~wait).any() and after.max() >= 2
    assert DemoReplay(tmp_path / "still", keys=keys).counts == {3: rows.shape[0]}
    plain = default_transition_keys(smoke(tmp_path / "plain"))
    make_demonstrations(inst, tmp_path / "plain", solvers=["swarm"], keys=plain, preferences=[0.5])
    assert STILL_KEY not in load_transitions(tmp_path / "plain").keys(True)
    with pytest.raises(ValueError, match=r"has no \('agents', 'still'\)"):
        DemoReplay(tmp_path / "plain", keys=keys)


def test_demo_stall_rule_trains_on_demonstrations_with_the_counts(tmp_path):
    cfg = smoke(tmp_path / "keys", "model.still_steps=4")
    inst = InstanceGenerator(12, 3, 3, seed=2).sample(3)
    make_demonstrations(
        inst,
        tmp_path / "demos",
        solvers=["swarm"],
        keys=default_transition_keys(cfg),
        preferences=[0.5],
    )
    demo = [f"demo.dataset={tmp_path / 'demos'}", "demo.stall_patience=2", "demo.stall_weight=3"]
    trainer = MFCEQTrainer(
        smoke(
            tmp_path / "run",
            "collector.total_frames=256",
            "model.still_steps=4",
            *demo,
            "demo.goal_margin=0.1",
        )
    )
    assert trainer.demo_loss.stall.patience == 2 and trainer.demo_loss.stall_weight == 3.0
    assert trainer.demo_loss.goal_margin == 0.1 and trainer.demo_loss.margin == 0.8
    trainer.train()
    assert trainer.frames >= 256
    with pytest.raises(ValueError, match="demo.stall_patience reads the still counts"):
        MFCEQTrainer(smoke(tmp_path / "no", *demo))
    with pytest.raises(ValueError, match="demo.stall_patience: escape patience"):
        MFCEQTrainer(
            smoke(tmp_path / "bad", "model.still_steps=4", *demo[:1], "demo.stall_patience=0")
        )
