"""``benchmarks/paper_tables.py``: the paper's numbers, and one tiny end-to-end run."""

from __future__ import annotations

import argparse
import json

import pytest

from benchmarks import paper_tables as pt
from benchmarks import planners
from maif.data import load_instances
from maif.evaluation.solvers import make_solver
from maif.trainers.cli import train_main


def test_paper_numbers_agree_with_the_planner_benchmark_and_themselves():
    for ours, ref in (
        (pt.PAPER_T2, planners.PAPER_T2),
        (pt.PAPER_T3, planners.PAPER_T3),
        (pt.PAPER_T4, planners.PAPER_T4),
    ):
        assert ours.keys() == ref.keys()
        for key, (spp, swarm) in ref.items():
            assert ours[key]["spp"] == spp and ours[key]["swarm"] == swarm
            for success, makespan, f_avg, mix in ours[key].values():
                assert 0 <= success <= 1 and abs((makespan + f_avg) / 2 - mix) < 0.011
    for lam, (makespan, f_avg, *mix) in pt.PAPER_T1.items():
        assert mix == pytest.approx(
            [x * makespan + (1 - x) * f_avg for x in pt.MIX_LAMBDAS], abs=0.011
        )
        # each MIX(lam) column of the paper's Table I is minimised by omega(lam)
        column = pt.MIX_LAMBDAS.index(lam)
        assert mix[column] == min(pt.PAPER_T1[other][2 + column] for other in pt.MIX_LAMBDAS)
    # Table I's omega(0.5) row is Table III's (48 x 48, f = 9) MFC-EQ row
    assert pt.PAPER_T3[(48, 9)]["mfceq"][1:] == (*pt.PAPER_T1[0.5][:2], pt.PAPER_T1[0.5][4])


def test_missing_checkpoint_is_a_clear_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as err:
        pt.main(["--checkpoint", str(tmp_path / "nope.pt"), "--out", str(tmp_path)])
    assert err.value.code == 2
    assert "MFC-EQ checkpoint" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def _mean_in_ci(cell: str) -> float:
    """The mean of a ``"m [lo, hi]"`` cell, checked to lie inside its interval."""
    mean, ci = cell.split(" ", 1)
    lo, hi = (float(x) for x in ci.strip("[]").split(","))
    assert lo <= float(mean) <= hi, cell
    return float(mean)


def test_confidence_intervals_and_cells():
    rows = [{"success": 1.0, "makespan": m, "F_avg": 2.0, "MIX(0.5)": m} for m in (10.0, 20.0)]
    rows = [{**r, **{f"MIX({lam:g})": 1.0 for lam in pt.MIX_LAMBDAS if lam != 0.5}} for r in rows]
    rows.append({"success": 0.0, "makespan": float("nan"), "F_avg": float("nan")})
    ci = pt.confidence_intervals(rows)
    assert ci["F_avg"] == (2.0, 2.0)
    assert 10.0 <= ci["makespan"][0] < 15.0 < ci["makespan"][1] <= 20.0
    assert 0.0 <= ci["success_rate"][0] < 2 / 3 < ci["success_rate"][1] <= 1.0
    summary = {"success_rate": 2 / 3, "makespan": 15.0, "F_avg": None, "ci": ci}
    assert pt.fmt_ci(summary, "makespan") == f"15.00 [{ci['makespan'][0]:.2f}, 20.00]"
    assert pt.fmt_ci(summary, "F_avg") == "-"
    assert _mean_in_ci(pt.fmt_ci(summary, "success_rate")) == 0.67


def test_result_files_name_repository_paths_relatively():
    assert pt.display_path(pt.REPO / "src" / "maif" / "checkpoints" / "mfceq.pt") == (
        "src/maif/checkpoints/mfceq.pt"
    )
    assert pt.display_path("/elsewhere/run.pt") == "/elsewhere/run.pt"


def _table(md: str) -> tuple[list[str], list[list[str]]]:
    lines = [ln for ln in md.splitlines() if ln.startswith("|")]
    split = [[c.strip() for c in ln.strip("|").split("|")] for ln in lines]
    return split[0], split[2:]


@pytest.mark.slow
def test_fig4_small_end_to_end_with_a_tiny_model(tmp_path):
    run = tmp_path / "run"
    argv = ["experiment=smoke", f"out_dir={run}", "progress=false", "eval.every=0"]
    assert train_main([*argv, "collector.total_frames=128"]) == 0
    out, raw = tmp_path / "results", tmp_path / "raw.json"
    args = ["--groups", "fig4_small", "--num", "2", "--workers", "1", "--checkpoint", str(run)]
    args += ["--sweep", "mfceq=0.1,0.9", "--sweep", "spp=0.5", "--sweep", "swarm=1.0"]
    args += ["--sweep", "jsa=1.0", "--out", str(out), "--cache", str(tmp_path / "cache")]
    assert pt.main([*args, "--json", str(raw), "--results-cache", str(tmp_path / "rc")]) == 0

    assert sorted(p.name for p in out.iterdir()) == ["paper_fig4_small.md", "paper_fig4_small.png"]
    assert (out / "paper_fig4_small.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the set came from `maif generate` through the cache
    (cached,) = (tmp_path / "cache").iterdir()
    assert cached.name == "L20_f3_M3_d0.15_n2_s0"

    md = (out / "paper_fig4_small.md").read_text()
    assert "--groups fig4_small" in md.splitlines()[2] and "Machine:" in md
    assert "Means over the successful instances" in md
    head, rows = _table(md)
    assert head == ["solver", "param", "success", "makespan", "F_avg", "MIX(0.5)", "runtime s"]
    assert [r[:2] for r in rows] == [
        ["MFC-EQ", "lam = 0.1"],
        ["MFC-EQ", "lam = 0.9"],
        ["SPP", "lam = 0.5"],
        ["SWARM", "w = 1"],
        ["JSA*", "eps = 1"],
    ]
    for row in rows:
        success = _mean_in_ci(row[2])
        assert 0 <= success <= 1
        if success == 0:
            assert row[3:6] == ["-"] * 3
        else:
            assert all(_mean_in_ci(c) >= 0 for c in row[3:6]) and float(row[6]) >= 0
    assert all(_mean_in_ci(r[2]) == 1.0 for r in rows[2:])  # the planners solve these sets

    records = json.loads(raw.read_text())
    assert [(r["solver"], r["param"]) for r in records] == [
        ("mfceq", 0.1),
        ("mfceq", 0.9),
        ("spp", 0.5),
        ("swarm", 1.0),
        ("jsa", 1.0),
    ]
    assert all(len(r["rows"]) == 2 and r["summary"]["num_instances"] == 2 for r in records)
    assert len(list((tmp_path / "rc").iterdir())) == 5  # a results cache file per row


def test_scattered_setting_runs_maif_generate_layout_scattered(tmp_path):
    setting = pt.MOVINGAI_SETTING
    assert setting.cache_name(num=5, seed=1) == "L32_scattered_M10_d0.1_n5_s1"
    args = setting.generate_args(5, 1, tmp_path / "set")
    assert "--layout=scattered" in args and not any("formation" in a for a in args)
    assert setting.describe() == "32 x 32, scattered starts and goals, M = 10"
    assert pt.Setting(32, 9, 10).cache_name(num=5, seed=1) == "L32_f9_M10_d0.1_n5_s1"
    assert "movingai" in pt.parse_groups("all")


def test_movingai_group_reads_scenario_files(tmp_path):
    import argparse

    from maif.metrics import formation_deviation

    rows = ["type octile", "height 4", "width 5", "map", "....@", ".....", ".....", "....."]
    (tmp_path / "m.map").write_text("\n".join(rows) + "\n")
    free = [(r, c) for r in range(4) for c in range(5) if (r, c) != (0, 4)]
    scens = []
    for k in range(3):  # scenario k: agent j from cell j to cell j + 1 + k (x = col, y = row)
        lines = ["version 1"]
        for j in range(12):
            (sy, sx), (gy, gx) = free[j], free[(j + 1 + k) % len(free)]
            lines.append(f"0\tm.map\t5\t4\t{sx}\t{sy}\t{gx}\t{gy}\t1")
        scens.append(tmp_path / f"m-{k}.scen")
        scens[-1].write_text("\n".join(lines) + "\n")
    args = argparse.Namespace(movingai_map=tmp_path / "m.map", movingai_scen=scens, num=2)
    td, text = pt.movingai_instances(args)
    # one instance per scenario file (capped by --num), its first 10 agents
    assert td["starts"].shape == (2, 10, 2) and td["grid"][0, 0, 4]
    assert td["starts"][1].tolist() == [list(c) for c in free[:10]]
    assert td["goals"][1].tolist() == [list(c) for c in free[2:12]]
    assert "`m.map` with the first 10 agents of each of 2 scenario files" in text
    assert float(formation_deviation(td["starts"][0], td["goals"][0])) > 0


def test_movingai_files_go_together(tmp_path, capsys):
    with pytest.raises(SystemExit) as err:
        pt.main(["--groups", "movingai", "--movingai-map", "m.map", "--out", str(tmp_path)])
    assert err.value.code == 2
    assert "--movingai-map and --movingai-scen go together" in capsys.readouterr().err


@pytest.mark.slow
def test_movingai_group_end_to_end_with_the_shipped_model(tmp_path):
    out, cache = tmp_path / "results", tmp_path / "cache"
    args = ["--groups", "movingai", "--num", "2", "--workers", "1", "--time-limit", "60"]
    args += ["--results-cache", str(tmp_path / "rc")]
    assert pt.main([*args, "--out", str(out), "--cache", str(cache)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["paper_movingai.md", "paper_movingai.png"]
    (cached,) = cache.iterdir()
    assert cached.name == "L32_scattered_M10_d0.1_n2_s0"  # from maif generate layout=scattered
    md = (out / "paper_movingai.md").read_text()
    assert "`maif generate layout=scattered map_size=32 agents=10 density=0.1`" in md
    head, rows = _table(md)
    assert head == ["instances", "solver", *pt.OURS_HEAD]
    # MFC-EQ runs as in Tables II-IV: mix_lambda 0.5, the shipped model's calibrated choice
    # for these scattered instances (its table for their setting, else their layout's, else the
    # general one)
    (lam,) = set(make_solver("mfceq", mix_lambda=0.5).network_preferences(load_instances(cached)))
    assert [r[:2] for r in rows] == [
        ["32x32, M=10", f"MFC-EQ (mix_lambda 0.5 -> net lam {lam:g})"],
        ["32x32, M=10", f"MFC-EQ + CS-PIBT shield (mix_lambda 0.5 -> net lam {lam:g})"],
        ["32x32, M=10", f"MFC-EQ + stall escape (mix_lambda 0.5 -> net lam {lam:g})"],
        [
            "32x32, M=10",
            f"MFC-EQ + stall escape + CS-PIBT shield (mix_lambda 0.5 -> net lam {lam:g})",
        ],
        ["32x32, M=10", "SPP (lam 0.5)"],
        ["32x32, M=10", "SWARM (w 1)"],
    ]
    assert all(_mean_in_ci(r[2]) == 1.0 for r in rows[4:])  # the planners solve them
    mfceq = _mean_in_ci(rows[0][2])  # the target is the pure policy's
    verdict = "met" if mfceq >= pt.MOVINGAI_TARGET else "not met"
    assert f"MFC-EQ success >= 0.75: {verdict} ({mfceq:.2f}; the pure policy's row)." in md
    assert "**MFC-EQ + stall escape** (beyond the paper; issue 15)" in md


def test_tables_add_the_shield_and_escape_rows_on_every_setting():
    extra = [
        ("mfceq_shield", "mfceq", 0.5, {"shield": "pibt"}),
        ("mfceq_escape", "mfceq", 0.5, {"escape": 3}),
        ("mfceq_escape_shield", "mfceq", 0.5, {"escape": 3, "shield": "pibt"}),
    ]
    for group, setting in (
        *(("table2", pt.Setting(L, 9, M)) for L in (32, 48, 64) for M in (10, 20, 30)),
        ("table3", pt.Setting(32, 9, 16)),
        ("table4", pt.Setting(32, 9, 10, dynamic=True, switch_step=30)),
        ("movingai", pt.MOVINGAI_SETTING),
    ):
        rows = pt.table_rows(group, setting)
        assert [r[0] for r in rows] == ["mfceq", *(r[0] for r in extra), "spp", "swarm"]
        assert rows[1:4] == extra
        assert rows[0] == ("mfceq", "mfceq", 0.5, {})  # the pure policy's row keeps its options
    assert [r[0] for r in pt.table_rows("table1", pt.Setting(48, 9, 16))] == [
        "mfceq",
        "spp",
        "swarm",
    ]
    assert pt.LABEL["mfceq_shield"] == "MFC-EQ + CS-PIBT shield"
    assert pt.LABEL["mfceq_escape"] == "MFC-EQ + stall escape"
    assert pt.LABEL["mfceq_escape_shield"] == "MFC-EQ + stall escape + CS-PIBT shield"
    assert pt.extra_row_notes({"mfceq", "spp", "swarm"}) == []
    notes = pt.extra_row_notes({"mfceq_shield", "mfceq_escape", "mfceq_escape_shield"})
    assert notes[0].startswith("**MFC-EQ + CS-PIBT shield**")
    assert notes[2].startswith("**MFC-EQ + stall escape**") and "`solver.escape=3`" in notes[2]
    assert notes[4].startswith("**MFC-EQ + stall escape + CS-PIBT shield**")


@pytest.mark.slow
def test_table2_shielded_row_end_to_end(tmp_path, monkeypatch):
    """Table II on one 32 x 32 setting, 2 instances, MFC-EQ rows only (the planners' rows are
    the other tests' business): the shielded row sits beside the pure one, without paper
    numbers."""
    title, key_name, items, paper = pt.table_settings("table2")
    monkeypatch.setattr(pt, "table_settings", lambda group: (title, key_name, items[:1], paper))
    monkeypatch.setattr(pt, "TABLE_SOLVERS", (("mfceq", 0.5),))
    out, raw = tmp_path / "results", tmp_path / "raw.json"
    args = ["--groups", "table2", "--num", "2", "--workers", "1", "--out", str(out)]
    args += ["--mfceq-option", "preference"]  # the raw omega(0.5), labelled "lam 0.5"
    args += ["--results-cache", str(tmp_path / "rc")]
    assert pt.main([*args, "--cache", str(tmp_path / "cache"), "--json", str(raw)]) == 0
    md = (out / "paper_table2.md").read_text()
    assert "**MFC-EQ + CS-PIBT shield** (beyond the paper; issue 15)" in md
    assert "**MFC-EQ + stall escape** (beyond the paper; issue 15)" in md
    head, rows = _table(md)
    assert head == ["(L, M)", "solver", *pt.OURS_HEAD, *pt.PAIRED_HEAD, *pt.PAPER_HEAD]
    assert [r[2 + len(pt.OURS_HEAD)] for r in rows] == ["-"] * 4  # no SWARM row here
    assert [r[:2] for r in rows] == [
        ["(32, 10)", "MFC-EQ (lam 0.5)"],
        ["(32, 10)", "MFC-EQ + CS-PIBT shield (lam 0.5)"],
        ["(32, 10)", "MFC-EQ + stall escape (lam 0.5)"],
        ["(32, 10)", "MFC-EQ + stall escape + CS-PIBT shield (lam 0.5)"],
    ]
    assert rows[0][-4:] == [f"{v:.2f}" for v in pt.PAPER_T2[(32, 10)]["mfceq"]]
    assert all(r[-4:] == ["-"] * 4 for r in rows[1:])
    records = json.loads(raw.read_text())
    assert [(r["row"], r["solver"], r.get("solver_options")) for r in records] == [
        ("mfceq", "mfceq", None),
        ("mfceq_shield", "mfceq", {"shield": "pibt"}),
        ("mfceq_escape", "mfceq", {"escape": 3}),
        ("mfceq_escape_shield", "mfceq", {"escape": 3, "shield": "pibt"}),
    ]
    assert len(list((tmp_path / "rc").iterdir())) == 4  # a cache file per row
    assert (out / "paper_table2.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_tables_run_mfceq_with_mix_lambda_by_default(tmp_path, monkeypatch):
    """Tables II-IV give MFC-EQ's 0.5 to ``solver.mix_lambda`` unless ``--mfceq-option
    preference`` asks for the raw network preference; the row label says which."""
    title, key_name, items, paper = pt.table_settings("table3")
    monkeypatch.setattr(pt, "table_settings", lambda group: (title, key_name, items[:1], paper))
    monkeypatch.setattr(pt, "instance_set", lambda *a, **k: None)
    seen = []

    def fake(name, param, td, args, option=None, extra=None, set_name=None):
        seen.append((name, option))
        summary = {"success_rate": 1.0, "makespan": 50.0, "F_avg": 10.0, "runtime_s": 0.1}
        summary.update({f"MIX({x})": 30.0 for x in pt.MIX_LAMBDAS})
        record = {"solver": name, "param": param, "summary": summary, "rows": []}
        if option:
            record.update(option=option, network_preference=0.8)
        return record

    monkeypatch.setattr(pt, "evaluate", fake)
    for flag, option, label in (
        ([], "mix_lambda", "MFC-EQ (mix_lambda 0.5 -> net lam 0.8)"),
        (["--mfceq-option", "preference"], "preference", "MFC-EQ (lam 0.5)"),
    ):
        seen.clear()
        args = argparse.Namespace(
            num=2, seed=0, cache=tmp_path, command="cmd", machine="m", revision="r",
            checkpoint=str(tmp_path / "c.pt"), checkpoint_info="-", time_limit=1.0, workers=1,
            mfceq_time_limit=1.0, device="cpu", quick=True, out=tmp_path,
            mfceq_option="mix_lambda" if not flag else "preference",
        )  # fmt: skip
        lines, _ = pt.run_table("table3", args, [])
        # the pure policy's row and the three extra rows, then the planners
        assert seen[:4] == [("mfceq", option)] * 4 and all(o is None for _, o in seen[4:])
        assert any(label in line for line in lines)


def test_tables_give_each_row_its_paired_mix_gap_to_swarm(tmp_path, monkeypatch):
    """Tables II-IV: every row but SWARM's gets the per-instance MIX(0.5) difference to SWARM
    over the instances both solved (hand-computed here), with its interval and count."""
    title, key_name, items, paper = pt.table_settings("table3")
    monkeypatch.setattr(pt, "table_settings", lambda group: (title, key_name, items[:1], paper))
    monkeypatch.setattr(pt, "instance_set", lambda *a, **k: None)
    nan = float("nan")
    per_instance = {  # MIX(0.5) per instance; nan = unsolved
        "mfceq": [30.0, 34.0, nan],
        "mfceq_shield": [nan, 32.0, 34.0],
        "mfceq_escape": [31.0, nan, 36.0],
        "spp": [36.0, 40.0, 44.0],
        "swarm": [32.0, 33.0, 35.0],
    }

    def fake(name, param, td, args, option=None, extra=None, set_name=None):
        row = {None: name, "pibt": "mfceq_shield"}[(extra or {}).get("shield")]
        row = "mfceq_escape" if extra and "escape" in extra else row
        rows = [{"success": float(v == v), "MIX(0.5)": v} for v in per_instance[row]]
        summary = {"success_rate": 1.0, "makespan": 50.0, "F_avg": 10.0, "runtime_s": 0.1}
        summary.update({f"MIX({x})": 30.0 for x in pt.MIX_LAMBDAS})
        return {"solver": name, "param": param, "summary": summary, "rows": rows}

    monkeypatch.setattr(pt, "evaluate", fake)
    args = argparse.Namespace(
        num=3, seed=0, cache=tmp_path, command="cmd", machine="m", revision="r",
        checkpoint=str(tmp_path / "c.pt"), checkpoint_info="-", time_limit=1.0, workers=1,
        mfceq_time_limit=1.0, device="cpu", quick=True, out=tmp_path, mfceq_option="preference",
    )  # fmt: skip
    lines, _ = pt.run_table("table3", args, [])
    head, rows = _table("\n".join(lines))
    col = head.index(pt.PAIRED_HEAD[0])
    gaps = {r[1].split(" (")[0]: r[col] for r in rows}
    assert gaps == {
        "MFC-EQ": "-0.50 [-2.00, 1.00] (2)",  # (30 - 32, 34 - 33): the third is unsolved
        "MFC-EQ + CS-PIBT shield": "-1.00 [-1.00, -1.00] (2)",  # (32 - 33, 34 - 35)
        "MFC-EQ + stall escape": "0.00 [-1.00, 1.00] (2)",  # (31 - 32, 36 - 35)
        "MFC-EQ + stall escape + CS-PIBT shield": "0.00 [-1.00, 1.00] (2)",  # the same
        "SPP": "6.67 [4.00, 9.00] (3)",  # (4, 7, 9)
        "SWARM": "-",
    }


def test_the_revision_line_ignores_the_runs_own_result_files(tmp_path, monkeypatch):
    import subprocess

    repo = tmp_path / "repo"
    (repo / "results").mkdir(parents=True)
    (repo / "code.py").write_text("a = 1\n")
    (repo / "results" / "paper_table2.md").write_text("old\n")
    git = ["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run([*git, "init", "-q"], check=True)
    subprocess.run([*git, "add", "."], check=True)
    subprocess.run([*git, "commit", "-qm", "init"], check=True)
    monkeypatch.setattr(pt, "REPO", repo)
    clean = pt.git_revision()
    assert clean != "unknown" and "uncommitted" not in clean
    # rewriting the committed result files of --out (or --json) is not a change of the code
    (repo / "results" / "paper_table2.md").write_text("new\n")
    assert "uncommitted" in pt.git_revision()
    assert pt.git_revision((repo / "results", None)) == clean
    assert pt.git_revision((tmp_path / "elsewhere", repo / "results")) == clean
    # a changed source file still is
    (repo / "code.py").write_text("a = 2\n")
    assert pt.git_revision((repo / "results",)) == clean + " (uncommitted changes)"
    assert "uncommitted" in pt.git_revision((repo,))  # --out at the root excludes nothing
