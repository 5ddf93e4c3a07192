"""``examples/torchrl_vdn.py``: TorchRL's stock VDN / QMIX trains on MAiFEnv and is scored like
``maif evaluate`` (issue 13)."""

from __future__ import annotations

import csv
import importlib.util
import json
import math
from pathlib import Path

import pytest
import torch

from maif.data import load_instances, make_instance_set, save_instances
from maif.data.solutions import METRIC_COLUMNS
from maif.envs import InstanceGenerator

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "torchrl_vdn.py"


def _example():
    spec = importlib.util.spec_from_file_location("torchrl_vdn", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _instances(path: Path) -> Path:
    """Two sampled 8x8 instances plus one that any policy solves: both agents packed on
    their goals in a walled 1x2 corridor (every move is reverted)."""
    sampled = InstanceGenerator(8, 2, 2, seed=5).sample(2)
    grid = torch.ones(8, 8, dtype=torch.bool)
    grid[0, :2] = False
    cells = torch.tensor([[0, 0], [0, 1]])
    packed = make_instance_set(grid, cells, cells.clone())
    save_instances(torch.cat([sampled, packed]), path)
    return path


@pytest.mark.slow
@pytest.mark.parametrize("mixer", ["vdn", "qmix"])
def test_example_trains_and_scores(tmp_path, mixer):
    insts = _instances(tmp_path / "instances")
    out = tmp_path / "scores"
    summary = _example().main(
        [
            "--mixer", mixer,
            "--instances", str(insts),
            "--out", str(out),
            "--map-size", "8",
            "--formation-size", "2",
            "--agents", "2",
            "--max-steps", "16",
            "--num-envs", "4",
            "--frames", "256",
            "--frames-per-batch", "64",
            "--updates-per-batch", "2",
            "--batch-size", "16",
            "--hidden", "16",
            "--anneal-frames", "128",
        ]
    )  # fmt: skip
    # the files `maif evaluate` writes, one metrics row per instance
    saved = json.loads((out / "summary.json").read_text())
    assert saved["solver"] == "torchrl_vdn" and saved["num_instances"] == 3
    rows = list(csv.DictReader((out / "metrics.csv").open()))
    assert len(rows) == 3 and list(rows[0]) == list(METRIC_COLUMNS)
    packed = rows[2]
    assert float(packed["success"]) == 1.0
    assert float(packed["makespan"]) == 0.0 and float(packed["F_avg"]) == 0.0
    for row in rows:  # solved rows carry finite scores; failures are recorded, never dropped
        if float(row["success"]) == 1.0:
            assert all(math.isfinite(float(row[k])) for k in ("makespan", "F_avg", "MIX(0.5)"))
    assert summary["num_success"] >= 1
    assert all(math.isfinite(summary[k]) for k in ("success_rate", "makespan", "F_avg", "MIX(0.5)"))
    assert load_instances(insts).shape[0] == 3  # the input set is left as it was


def test_example_rejects_a_set_of_another_team_size(tmp_path):
    insts = _instances(tmp_path / "instances")  # 2 agents per instance
    with pytest.raises(ValueError, match="has 2 agents per instance, not --agents 3"):
        _example().main(["--instances", str(insts), "--out", str(tmp_path / "o"), "--agents", "3"])
