"""``benchmarks/compare_models.py``: two checkpoints' paper-table rows, paired per instance."""

from __future__ import annotations

import json
import logging

import pytest

from benchmarks import compare_models as cm

NAN = float("nan")


def record(success, mix, *, param=0.5, shield=None, num_agents=10):
    rows = [{"success": float(s), "MIX(0.5)": m} for s, m in zip(success, mix, strict=True)]
    out = {
        "group": "table2",
        "key": f"(32, {num_agents})",
        "row": "mfceq_shield" if shield else "mfceq",
        "setting": {"map_size": 32, "formation_size": 9, "num_agents": num_agents},
        "solver": "mfceq",
        "param": param,
        "option": "mix_lambda",
        "rows": rows,
    }
    if shield:
        out["solver_options"] = {"shield": shield}
    return out


def test_rows_pair_by_setting_and_instances(tmp_path, caplog):
    old = [
        record([1, 1, 0, 1], [40.0, 30.0, NAN, 20.0]),
        record([1, 1], [1.0, 2.0], num_agents=20),  # only in the old file
        {"solver": "swarm", "rows": []},  # planners are left alone
    ]
    new = [record([1, 0, 1, 1], [38.0, NAN, 50.0, 21.0])]
    (tmp_path / "old.json").write_text(json.dumps(old))
    (tmp_path / "new.json").write_text(json.dumps(new))
    with caplog.at_level(logging.INFO, logger="compare_models"):
        assert cm.main([str(tmp_path / "old.json"), str(tmp_path / "new.json")]) == 0
    lines = [r.message for r in caplog.records]
    assert any("only in one file" in m and "(32, 20)" in m for m in lines)
    (row,) = [m for m in lines if m.startswith("| table2 (32, 10) mfceq ")]
    # both 0.75; instance 1 only old, instance 2 only new; paired over 0 and 3: (-2 + 1) / 2
    assert row.startswith("| table2 (32, 10) mfceq mix_lambda=0.5 | 0.75 | 0.75 | 1 / 1 | -0.50 [")
    assert row.endswith("(2) |")


def test_rows_of_other_instance_sets_are_refused():
    with pytest.raises(ValueError, match="different instance sets"):
        cm.compare_rows(record([1], [1.0]), record([1, 1], [1.0, 2.0]), "MIX(0.5)")


def test_the_shield_row_is_its_own_row_and_duplicates_are_refused(tmp_path):
    pure, shield = record([1, 0], [30.0, NAN]), record([1, 1], [31.0, 33.0], shield="pibt")
    (tmp_path / "a.json").write_text(json.dumps([pure, shield]))
    assert len(cm._load(tmp_path / "a.json")) == 2
    (tmp_path / "b.json").write_text(json.dumps([pure, pure]))
    with pytest.raises(ValueError, match="two MFC-EQ rows"):
        cm._load(tmp_path / "b.json")


def test_no_common_row_is_an_error(tmp_path):
    (tmp_path / "a.json").write_text(json.dumps([record([1], [1.0])]))
    (tmp_path / "b.json").write_text(json.dumps([record([1], [1.0], shield="pibt")]))
    with pytest.raises(SystemExit):
        cm.main([str(tmp_path / "a.json"), str(tmp_path / "b.json")])
