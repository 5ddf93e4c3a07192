"""The target network's updater: Polyak averaging (``soft``) or a periodic copy (``hard``)."""

from __future__ import annotations

import pytest
import torch
from torchrl.objectives import HardUpdate, SoftUpdate

from maif.trainers import MFCEQTrainer, builders, load_config
from maif.trainers.checkpoint import read_checkpoint


def smoke(tmp_path, *extra):
    return load_config(["experiment=smoke", f"out_dir={tmp_path}", "progress=false", *extra])


def _loss(cfg):
    return builders.make_loss(builders.make_value_network(cfg.model, cfg.env.fov), cfg.loss)


def _same(a, b) -> bool:
    pairs = zip(a.values(True, True), b.values(True, True), strict=True)
    return all(torch.equal(x, y) for x, y in pairs)


def test_hard_update_copies_every_period_updates(tmp_path):
    cfg = smoke(tmp_path, "loss.target_update=hard", "loss.target_period=3")
    loss = _loss(cfg)
    updater = builders.make_target_updater(loss, cfg.loss)
    assert isinstance(updater, HardUpdate)
    online, target = loss.value_network_params, loss.target_value_network_params
    copies = []
    for _ in range(7):
        with torch.no_grad():
            for p in online.values(True, True):
                p.add_(0.1)
        before = target.clone()
        updater.step()
        copies.append(not _same(before, target))
        if copies[-1]:
            assert _same(online, target)
    assert copies == [False, False, True, False, False, True, False]


def test_soft_update_is_the_default(tmp_path):
    cfg = smoke(tmp_path)
    assert cfg.loss.target_update == "soft"
    assert isinstance(builders.make_target_updater(_loss(cfg), cfg.loss), SoftUpdate)


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("loss.target_update=polyak", "loss.target_update must be 'soft' or 'hard', got 'polyak'"),
        ("loss.target_period=0", "loss.target_period must be an int >= 1, got 0"),
        ("loss.target_tau=0", r"loss.target_tau must lie in \(0, 1\], got 0.0"),
    ],
)
def test_bad_target_update_settings_name_the_key(tmp_path, override, message):
    extra = ["loss.target_update=hard"] if "period" in override else []
    cfg = smoke(tmp_path, *extra, override)
    with pytest.raises(ValueError, match=message):
        builders.make_target_updater(_loss(cfg), cfg.loss)
    with pytest.raises(ValueError, match=message):
        MFCEQTrainer(cfg)


def test_resumed_hard_updates_keep_their_phase(tmp_path):
    cfg = smoke(
        tmp_path,
        "loss.target_update=hard",
        "loss.target_period=7",
        "max_iterations=3",
        "eval.every=0",
    )
    trainer = MFCEQTrainer(cfg).train()
    updates = read_checkpoint(tmp_path)["counters"]["updates"]
    assert updates == trainer.updates and updates % 7 != 0
    assert trainer.target_updater.counter == updates % 7
    hard = ["loss.target_update=hard", "loss.target_period=7"]
    other = MFCEQTrainer(smoke(tmp_path / "other", *hard))
    other.load(trainer.checkpoint_path)
    assert other.target_updater.counter == updates % 7
