"""Fixtures of the reliability tests."""

from __future__ import annotations

import pytest

from tests.reliability.helpers import TINY


@pytest.fixture
def tiny_run(tmp_path):
    """A finished one-batch training run directory (checkpoint and CSV logs)."""
    from maif.trainers.cli import train_main

    run = tmp_path / "run"
    assert train_main([*TINY, f"out_dir={run}"]) == 0
    return run
