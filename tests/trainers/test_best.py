"""Held-out evaluation sets, the best checkpoint (eval.best) and early stopping (eval.patience)."""

from __future__ import annotations

import pytest
import torch

from maif.data import save_instances
from maif.envs import InstanceGenerator
from maif.trainers import MFCEQTrainer, load_config
from maif.trainers.best import BestTracker
from maif.trainers.checkpoint import read_checkpoint


def smoke(tmp_path, *extra):
    return load_config(["experiment=smoke", f"out_dir={tmp_path}", "progress=false", *extra])


def heldout_set(path, num=3, seed=5, num_agents=3):
    gen = InstanceGenerator(map_size=12, formation_size=3, num_agents=num_agents, seed=seed)
    return save_instances(gen.sample(num), path)


def rates(*values, mix=40.0):
    return [{"eval/heldout/success_rate": v, "eval/heldout/MIX(0.5)": mix} for v in values]


# ---------------------------------------------------------------- BestTracker
def test_a_success_rate_is_maximised_and_ties_go_to_the_lower_mix():
    best = BestTracker("heldout/success_rate", heldout=["a"])
    assert best.update(rates(0.5, mix=40.0)[0], frames=10)
    assert not best.update(rates(0.5, mix=41.0)[0], frames=20)  # a tie, but a higher MIX
    assert best.update(rates(0.5, mix=39.0)[0], frames=30)  # a tie at a lower MIX
    assert not best.update(rates(0.25, mix=1.0)[0], frames=40)
    assert (best.value, best.tie, best.frames, best.stale) == (0.5, 39.0, 30, 1)


def test_a_path_metric_is_minimised_and_an_evaluation_that_solved_nothing_never_improves_it():
    best = BestTracker("MIX(0.5)")
    assert not best.update({"eval/success_rate": 0.0}, frames=1)  # no MIX: nothing solved
    assert best.update({"eval/success_rate": 0.5, "eval/MIX(0.5)": 50.0}, frames=2)
    assert not best.update({"eval/success_rate": 1.0, "eval/MIX(0.5)": 51.0}, frames=3)
    assert best.update({"eval/success_rate": 0.5, "eval/MIX(0.5)": 49.0}, frames=4)
    assert (best.value, best.frames, best.stale) == (49.0, 4, 0)


def test_patience_counts_the_evaluations_since_the_best():
    best = BestTracker("heldout/a/success_rate", patience=2, heldout=["a"])
    for k, value in enumerate([0.2, 0.6, 0.6, 0.4]):
        best.update({"eval/heldout/a/success_rate": value}, frames=k)
        assert best.exhausted == (k == 3)


def test_state_round_trip_and_a_state_of_another_metric():
    best = BestTracker("success_rate", patience=3)
    best.update({"eval/success_rate": 0.75, "eval/MIX(0.5)": 30.0}, frames=64)
    best.update({"eval/success_rate": 0.5}, frames=128)
    other = BestTracker("success_rate", patience=3)
    assert other.load_state_dict(best.state_dict())
    assert (
        other.state_dict()
        == best.state_dict()
        == {
            "metric": "success_rate",
            "value": 0.75,
            "tie": 30.0,
            "frames": 64,
            "stale": 1,
        }
    )
    fresh = BestTracker("makespan")
    assert not fresh.load_state_dict(best.state_dict()) and fresh.value is None


@pytest.mark.parametrize(
    ("metric", "kwargs", "message"),
    [
        ("succes_rate", {}, "'succes_rate' is not an evaluation metric; known: success_rate"),
        ("heldout/success_rate", {}, "reads the held-out sets: set eval.instances"),
        ("heldout/b/success_rate", {"heldout": ["a"]}, "with <set> one of a"),
        ("success_rate", {"heldout": ["a"], "level_metrics": False}, "eval.num_episodes=0"),
        ("success_rate", {"patience": -1}, "eval.patience must be >= 0"),
    ],
)
def test_bad_metrics_name_what_an_evaluation_has(metric, kwargs, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        BestTracker(metric, **kwargs)


def test_a_rate_the_evaluation_lacks_names_the_ones_it_has():
    best = BestTracker("success_rate_M30")
    with pytest.raises(KeyError, match="no eval/success_rate_M30; has MIX.*success_rate_M10"):
        best.update({"eval/success_rate_M10": 1.0, "eval/MIX(0.5)": 3.0}, frames=0)


# ---------------------------------------------------------------- the trainer
def test_heldout_sets_are_evaluated_logged_and_unchanged(tmp_path):
    a, b = heldout_set(tmp_path / "sets" / "a"), heldout_set(tmp_path / "sets" / "b", seed=6)
    before = {p.name: p.read_bytes() for p in sorted(a.iterdir()) if p.is_file()}
    cfg = smoke(tmp_path / "run", f"eval.instances=[{a},{b}]", "eval.num_episodes=0")
    trainer = MFCEQTrainer(cfg)
    metrics = trainer.evaluate()
    assert "eval/success_rate" not in metrics  # the level's sampled evaluation is off
    for group in ("eval/heldout/", "eval/heldout/a/", "eval/heldout/b/"):
        assert 0.0 <= metrics[group + "success_rate"] <= 1.0
    pooled = (metrics["eval/heldout/a/success_rate"] + metrics["eval/heldout/b/success_rate"]) / 2
    assert metrics["eval/heldout/success_rate"] == pytest.approx(pooled)  # two sets of three
    # the same instances at every evaluation: a greedy policy gives the same metrics
    assert trainer.evaluate() == metrics
    assert list((tmp_path / "run").glob("logs/*/scalars/eval/heldout/a/success_rate.csv"))
    assert before == {p.name: p.read_bytes() for p in sorted(a.iterdir()) if p.is_file()}


def test_the_best_checkpoint_is_kept_and_patience_stops_the_run(tmp_path):
    a = heldout_set(tmp_path / "a")
    cfg = smoke(
        tmp_path / "run",
        f"eval.instances=[{a}]",
        "eval.every=1",
        "eval.best=heldout/success_rate",
        "eval.patience=2",
        "collector.total_frames=1024",
        "checkpoint_every=0",
    )
    trainer = MFCEQTrainer(cfg)
    scripted = iter(rates(0.25, 0.5, 0.5, 0.25, 1.0))  # the best at the second evaluation
    seen = []

    def evaluate():
        seen.append(trainer.frames)
        return next(scripted)

    trainer.evaluate = evaluate
    trainer.train()
    frames_per_batch = cfg.collector.frames_per_batch
    assert seen == [frames_per_batch * k for k in (1, 2, 3, 4)]  # stopped before the fifth
    assert trainer.stop_requested.startswith("no new best eval/heldout/success_rate in 2")
    best = read_checkpoint(trainer.best_path)
    assert best["counters"]["frames"] == 2 * frames_per_batch
    assert best["best"] == {
        "metric": "heldout/success_rate",
        "value": 0.5,
        "tie": 40.0,
        "frames": 2 * frames_per_batch,
        "stale": 0,
    }
    assert not trainer.best_path.with_name("best.pt.buffer").exists()
    last = read_checkpoint(trainer.checkpoint_path)  # the stopped run's own checkpoint
    assert last["counters"]["frames"] == 4 * frames_per_batch and last["best"]["stale"] == 2


def test_a_resumed_run_keeps_its_best(tmp_path):
    a = heldout_set(tmp_path / "a")
    extra = [f"eval.instances=[{a}]", "eval.every=1", "eval.best=heldout/success_rate"]
    first = MFCEQTrainer(smoke(tmp_path / "run", *extra, "collector.total_frames=128"))
    scripted = iter(rates(0.75, 0.5))
    first.evaluate = lambda: next(scripted)
    first.train()
    cfg = smoke(tmp_path / "run", *extra, f"resume={tmp_path / 'run'}")
    cfg.collector.total_frames = 256
    again = MFCEQTrainer(cfg)
    again.load(again.checkpoint_path)
    assert (again.best.value, again.best.frames, again.best.stale) == (0.75, 64, 1)
    scripted = iter(rates(0.5, 0.5))  # no better than the first run's best
    again.evaluate = lambda: next(scripted)
    again.train()
    assert read_checkpoint(again.best_path)["counters"]["frames"] == 64


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["eval.patience=3"], "eval.patience counts evaluations without a new eval.best"),
        (["eval.best=success_rate", "eval.every=0"], "eval.best needs evaluations"),
        (["eval.instances=[{d}/missing]"], "instance set directory .*missing' does not exist"),
        (["eval.instances=[{d}/a,{d}/x/a]"], "eval.instances names two sets 'a'"),
    ],
)
def test_bad_evaluation_configs(tmp_path, extra, message):
    heldout_set(tmp_path / "a")
    heldout_set(tmp_path / "x" / "a")
    extra = [e.replace("{d}", str(tmp_path)) for e in extra]
    with pytest.raises(ValueError, match=message):
        MFCEQTrainer(smoke(tmp_path / "run", *extra))


def test_heldout_metrics_are_those_of_the_evaluation_policy_on_the_set(tmp_path, monkeypatch):
    import maif.trainers.trainer as trainer_module
    from maif.metrics import path_metrics

    a = heldout_set(tmp_path / "a", num=2)
    extra = ["eval.preference=0.7", "eval.beta=9", "eval.num_episodes=0"]
    cfg = smoke(tmp_path / "run", f"eval.instances=[{a}]", *extra)
    trainer = MFCEQTrainer(cfg)
    insts, seen = trainer.heldout["a"], {}
    # the first instance solved in one (teleporting) step, the second one left at its starts
    paths = [
        torch.stack([insts["starts"][0], insts["goals"][0]], dim=1),
        torch.stack([insts["starts"][1], insts["starts"][1]], dim=1),
    ]

    def rollout(network, instances, **kwargs):
        seen.update(kwargs, instances=instances)
        return {"paths": paths}

    monkeypatch.setattr(trainer_module, "greedy_rollout", rollout)
    metrics = trainer.evaluate()
    assert seen["instances"] is insts and (seen["lam"], seen["beta"]) == (0.7, 9.0)
    solved = path_metrics(paths[0], insts["goals"][0])
    assert metrics["eval/heldout/a/success_rate"] == metrics["eval/heldout/success_rate"] == 0.5
    assert metrics["eval/heldout/a/MIX(0.5)"] == pytest.approx(solved["MIX(0.5)"])
    assert metrics["eval/heldout/makespan"] == 1.0
