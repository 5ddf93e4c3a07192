"""The Ray collector backend on a local Ray instance started by the test."""

from __future__ import annotations

import shutil
import tempfile

import pytest

from maif.trainers import MFCEQTrainer, load_config

ray = pytest.importorskip("ray")


@pytest.fixture
def local_ray():
    # a short temp dir: Ray's unix socket paths are limited to 107 bytes
    tmp = tempfile.mkdtemp(prefix="ray", dir="/tmp")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, _temp_dir=tmp)
    yield
    ray.shutdown()
    shutil.rmtree(tmp, ignore_errors=True)


@pytest.mark.slow
def test_ray_backend_trains(tmp_path, local_ray):
    cfg = load_config(
        [
            "experiment=smoke",
            f"out_dir={tmp_path / 'run'}",
            "progress=false",
            "collector.backend=ray",
            "collector.num_collectors=1",
            "collector.total_frames=128",
            "eval.every=0",
        ]
    )
    trainer = MFCEQTrainer(cfg).train()
    assert trainer.frames == 128 and trainer.updates > 0
