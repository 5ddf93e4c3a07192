"""Small helpers shared by the reliability tests."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

#: A one-batch smoke run: what the checkpoint and out_dir tests train.
TINY = [
    "experiment=smoke",
    "progress=false",
    "collector.total_frames=64",
    "eval.every=0",
]


def sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@pytest.fixture
def tiny_run(tmp_path):
    """A finished one-batch training run directory (checkpoint and CSV logs)."""
    from maif.trainers.cli import train_main

    run = tmp_path / "run"
    assert train_main([*TINY, f"out_dir={run}"]) == 0
    return run
