"""Solution sets: build, save, load, and clear errors on corrupt directories."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from maif.data.solutions import (
    METRIC_COLUMNS,
    load_solutions,
    make_solution_set,
    save_solutions,
    summarize,
    validate_solution_set,
)


def example():
    p0 = np.array([[[0, 0], [0, 1], [0, 2]]])  # T = 2
    p1 = np.array([[[1, 1], [1, 2]]])  # T = 1
    td = make_solution_set(
        [p0, p1, None],
        num_agents=1,
        makespan=[2, 1, -1],
        runtime_s=[0.5, 0.25, 3.0],
        starts=torch.tensor([[[0, 0]], [[1, 1]], [[2, 2]]]),
    )
    rows = [
        {"success": 1.0, "makespan": 2.0, "F_avg": 1.0, "MIX(0.5)": 1.5, "runtime_s": 0.5},
        {"success": 1.0, "makespan": 1.0, "F_avg": 0.0, "MIX(0.5)": 0.5, "runtime_s": 0.25},
        {"success": 0.0, "runtime_s": 3.0},
    ]
    return td, rows


def test_make_pads_and_marks_failures():
    td, _ = example()
    assert td["paths"].shape == (3, 1, 3, 2) and td["paths"].dtype == torch.int64
    assert td["paths"][1, 0, -1].tolist() == [1, 2]  # padded by repeating the last cell
    assert td["paths"][2, 0].tolist() == [[2, 2]] * 3  # a failure holds its start
    assert td["success"].tolist() == [True, True, False]
    assert td["makespan"].tolist() == [2, 1, -1]
    assert td["runtime_s"].dtype == torch.float64


def test_roundtrip(tmp_path):
    td, rows = example()
    save_solutions(td, tmp_path / "s", rows)
    td2, rows2, summary = load_solutions(tmp_path / "s")
    assert (td2 == td).all()
    assert rows2[0]["makespan"] == 2.0 and np.isnan(rows2[2]["F_avg"])
    assert summary["success_rate"] == pytest.approx(2 / 3)
    assert summary["makespan"] == pytest.approx(1.5) and summary["F_avg"] == pytest.approx(0.5)
    assert summary["runtime_s"] == pytest.approx(0.375)
    # the memmap is readable without maif
    assert TensorDict.load_memmap(tmp_path / "s")["makespan"].tolist() == [2, 1, -1]


def test_summarize_empty_and_all_failed():
    assert summarize([])["success_rate"] == 0.0
    s = summarize([{"success": 0.0, "runtime_s": 1.0}])
    assert s["makespan"] is None and s["runtime_s_all"] == 1.0


def test_structural_errors():
    td, rows = example()
    bad = td.clone()
    bad["makespan"] = torch.tensor([2, 1, 0])
    with pytest.raises(ValueError, match="makespan -1"):
        validate_solution_set(bad)
    bad = td.clone()
    bad["success"] = torch.tensor([1, 1, 0])
    with pytest.raises(ValueError, match="must be torch.bool"):
        validate_solution_set(bad)
    with pytest.raises(ValueError, match="missing"):
        validate_solution_set(td.exclude("runtime_s"))
    with pytest.raises(ValueError, match="rows"):
        save_solutions(td, "/tmp/never", rows[:2])
    with pytest.raises(ValueError, match="paths must be"):
        make_solution_set([np.zeros((2, 1, 2))], num_agents=1, makespan=[0], runtime_s=[0.0])


def test_corrupt_directories(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        load_solutions(tmp_path / "none")
    td, rows = example()
    d = save_solutions(td, tmp_path / "s", rows)
    (d / "summary.json").write_text("{not json")
    with pytest.raises(ValueError, match="not JSON"):
        load_solutions(d)
    d = save_solutions(td, tmp_path / "s2", rows)
    text = (d / "metrics.csv").read_text().splitlines()
    (d / "metrics.csv").write_text("\n".join(text[:-1]) + "\n")
    with pytest.raises(ValueError, match="2 rows for 3"):
        load_solutions(d)
    (d / "metrics.csv").write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="columns"):
        load_solutions(d)
    d = save_solutions(td, tmp_path / "s3", rows)
    (d / "metrics.csv").unlink()
    with pytest.raises(ValueError, match="no metrics.csv"):
        load_solutions(d)
    d = save_solutions(td, tmp_path / "s4", rows)
    meta = json.loads((d / "meta.json").read_text())
    (d / "meta.json").write_text(json.dumps({**meta, "shape": [7]}) + "garbage")
    with pytest.raises(ValueError, match="readable"):
        load_solutions(d)
    assert list(METRIC_COLUMNS)[:3] == ["success", "makespan", "F_avg"]
