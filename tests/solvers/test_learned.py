"""The learned solver with the model shipped inside the package."""

from __future__ import annotations

import json
from pathlib import Path

import maif
from maif.cli import main
from maif.data import save_instances
from maif.envs import InstanceGenerator
from maif.solvers.learned import PACKAGED_CHECKPOINT

#: the shipped model solved 16 / 16 of these instances when it was committed (the fourth, v4h:
#: 16 / 16, also greedy);
#: the margin absorbs float differences between machines, not a worse model
SHIPPED_MIN_SUCCESS = 0.85


def test_the_shipped_model_solves_instances_without_a_checkpoint(tmp_path):
    """``maif evaluate solver=mfceq`` uses the model inside the package (issue 6)."""
    assert PACKAGED_CHECKPOINT.is_file()
    assert PACKAGED_CHECKPOINT.stat().st_size <= 20 * 2**20
    save_instances(InstanceGenerator(32, 9, 10, seed=2024).sample(16), tmp_path / "set")
    argv = ["evaluate", "solver=mfceq", f"instances={tmp_path / 'set'}", f"out={tmp_path / 'o'}"]
    assert main([*argv, "progress=false"]) == 0
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["success_rate"] >= SHIPPED_MIN_SUCCESS


def test_the_shipped_checkpoint_path_is_inside_the_package():
    assert PACKAGED_CHECKPOINT == Path(maif.__file__).resolve().parent / "checkpoints" / "mfceq.pt"
