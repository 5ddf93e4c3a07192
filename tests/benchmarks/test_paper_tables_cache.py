"""``benchmarks/paper_tables.py``'s per-row results cache (``--results-cache``)."""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

import pytest
import torch

from benchmarks import paper_tables as pt
from maif.data import make_instance_set
from maif.data.solutions import METRIC_COLUMNS
from maif.envs.grid import parse_map
from maif.evaluation import runner

#: Two instances that SWARM solves in a fraction of a second, and the same shapes moved about.
SET_A = ("a.A\n...\nb.B", "a..\n.A.\nb.B")
SET_B = ("a.A\nb.B\n...", "a..\nb.B\n.A.")
ORIGIN = {"machine": "box", "revision": "abc", "workers": 1, "command": "cmd"}


def _set(maps: tuple[str, ...]):
    return torch.cat([make_instance_set(**parse_map(m)) for m in maps])


def _args(tmp_path, **kw) -> argparse.Namespace:
    ckpt = tmp_path / "model.pt"
    if not ckpt.exists():
        ckpt.write_bytes(b"weights v1")
    args = {
        "checkpoint": str(ckpt),
        "device": "cpu",
        "mfceq_time_limit": 30.0,
        "time_limit": 30.0,
        "workers": 1,
        "row_cache": pt.ResultsCache(tmp_path / "rc", ORIGIN),
    }
    return argparse.Namespace(**{**args, **kw})


@pytest.fixture
def solved(monkeypatch):
    """Counts the rows actually computed (calls of ``run_solver``)."""
    calls = []
    real = runner.run_solver

    def counting(solver, td, **kw):
        calls.append(solver.name)
        return real(solver, td, **kw)

    monkeypatch.setattr(runner, "run_solver", counting)
    return calls


def _files(tmp_path) -> list[str]:
    return sorted(p.name for p in (tmp_path / "rc").iterdir())


def test_a_second_evaluation_loads_the_row_and_gives_the_same_record(tmp_path, solved, caplog):
    args, td = _args(tmp_path), _set(SET_A)
    first = pt.evaluate("swarm", 1.0, td, args, set_name="tiny_n2")
    assert solved == ["swarm"] and first["summary"]["success_rate"] == 1.0
    assert "cached" not in first
    (name,) = _files(tmp_path)
    stored = first.pop("stored")  # a computed row names the file it was written to
    assert stored["file"].endswith(name) and stored["machine"] == "box"
    assert name.startswith("swarm_tiny_n2_") and name.endswith(".json")
    entry = json.loads((tmp_path / "rc" / name).read_text())
    assert entry["measured"]["machine"] == "box" and entry["measured"]["revision"] == "abc"
    assert entry["measured"]["time"][:2] == "20"  # an ISO date
    assert len(entry["result"]["rows"]) == 2 and entry["result"]["statuses"] == {"solved": 2}
    assert entry["key"]["options"] == {"w": 1.0, "time_limit_s": 30.0}

    with caplog.at_level(logging.INFO, logger="benchmarks.paper_tables"):
        second = pt.evaluate("swarm", 1.0, td, args, set_name="tiny_n2")
    assert solved == ["swarm"]  # loaded, not computed
    cached = second.pop("cached")
    assert cached["time"] == entry["measured"]["time"] == stored["time"]
    assert cached["file"] == stored["file"]
    assert second == first  # summary (wall time, CIs) and per-instance rows
    assert pt.ours_cells(second["summary"]) == pt.ours_cells(first["summary"])
    assert "cached: swarm w=1 on 2: success 1.00" in caplog.text
    assert f"measured {cached['time']}" in caplog.text


def test_what_changes_the_result_misses(tmp_path, solved):
    td = _set(SET_A)
    pt.evaluate("swarm", 1.0, td, _args(tmp_path), set_name="tiny_n2")
    # another planner time limit, parameter, instance content or set name: computed anew
    pt.evaluate("swarm", 1.0, td, _args(tmp_path, time_limit=20.0), set_name="tiny_n2")
    pt.evaluate("swarm", 1.1, td, _args(tmp_path), set_name="tiny_n2")
    pt.evaluate("swarm", 1.0, _set(SET_B), _args(tmp_path), set_name="tiny_n2")
    pt.evaluate("swarm", 1.0, td, _args(tmp_path), set_name="tiny_other_n2")
    assert solved == ["swarm"] * 5 and len(_files(tmp_path)) == 5
    # the same again: all five hit
    pt.evaluate("swarm", 1.0, td, _args(tmp_path, time_limit=20.0), set_name="tiny_n2")
    pt.evaluate("swarm", 1.0, _set(SET_B), _args(tmp_path), set_name="tiny_n2")
    assert len(solved) == 5


def test_an_mfceq_row_is_keyed_by_its_checkpoint_bytes_device_and_option(tmp_path):
    cache, td = pt.ResultsCache(tmp_path / "rc", ORIGIN), _set(SET_A)
    ckpt = tmp_path / "model.pt"
    ckpt.write_bytes(b"weights v1")
    opts = {"mix_lambda": 0.5, "checkpoint": str(ckpt), "device": "cpu", "time_limit_s": 30.0}

    def key(**kw):
        return cache.key("mfceq", {**opts, **kw}, td, "tiny_n2")

    k = key()
    assert k["options"]["checkpoint"] == "sha256:" + pt.file_sha256(ckpt)
    assert k["sources"]["files"] == list(pt.MFCEQ_SOURCES)
    row = {c: 1.0 for c in METRIC_COLUMNS}
    cache.store(k, {"rows": [row, row], "statuses": {"solved": 2}, "wall_s": 1.0})
    assert cache.load(key()) is not None
    moved = tmp_path / "moved.pt"
    moved.write_bytes(ckpt.read_bytes())
    assert cache.load(key(checkpoint=str(moved))) is not None  # the same bytes elsewhere
    assert cache.load(key(device="cuda")) is None
    assert cache.load(key(shield="pibt")) is None  # the shielded row
    assert cache.load(key(time_limit_s=10.0)) is None  # --mfceq-time-limit
    raw = {k_: v for k_, v in opts.items() if k_ != "mix_lambda"}
    assert cache.load(cache.key("mfceq", {"preference": 0.5, **raw}, td, "tiny_n2")) is None
    ckpt.write_bytes(b"weights v2")  # another checkpoint under the same path
    assert cache.load(key()) is None
    assert cache.key("swarm", {"w": 1.0}, td, "t")["sources"]["files"] == list(pt.PLANNER_SOURCES)


class _StopError(Exception):
    pass


def test_evaluate_keys_mfceq_rows_by_the_mfceq_options_only(tmp_path):
    """What ``evaluate`` hands the cache: the planner time limit is in a planner row's key
    and not in an MFC-EQ row's, ``--mfceq-option`` picks the option name."""
    seen = []

    class Recorder:
        def key(self, name, opts, td, set_name):
            seen.append((name, opts, set_name))
            raise _StopError

    for name, option in (("mfceq", "mix_lambda"), ("mfceq", None), ("spp", None)):
        for time_limit in (30.0, 5.0):
            args = _args(tmp_path, time_limit=time_limit, mfceq_time_limit=20.0)
            args.row_cache = Recorder()
            with pytest.raises(_StopError):
                pt.evaluate(name, 0.5, None, args, option=option, set_name="s")
    ckpt = str(tmp_path / "model.pt")
    mfceq = {"checkpoint": ckpt, "device": "cpu", "time_limit_s": 20.0}
    assert seen == [
        ("mfceq", {"mix_lambda": 0.5, **mfceq}, "s"),
        ("mfceq", {"mix_lambda": 0.5, **mfceq}, "s"),
        ("mfceq", {"preference": 0.5, **mfceq}, "s"),
        ("mfceq", {"preference": 0.5, **mfceq}, "s"),
        ("spp", {"lam": 0.5, "time_limit_s": 30.0}, "s"),
        ("spp", {"lam": 0.5, "time_limit_s": 5.0}, "s"),
    ]
    args.row_cache = Recorder()
    with pytest.raises(ValueError, match="set_name"):
        pt.evaluate("spp", 0.5, None, args)


def _truncate(text: str) -> str:
    return text[: len(text) // 2]


def _drop_a_row(text: str) -> str:
    entry = json.loads(text)
    entry["result"]["rows"].pop()
    return json.dumps(entry)


def _another_key(text: str) -> str:  # a file copied over from another row
    entry = json.loads(text)
    entry["key"]["options"]["w"] = 1.5
    return json.dumps(entry)


def _no_number(text: str) -> str:
    entry = json.loads(text)
    entry["result"]["rows"][0]["makespan"] = "12"
    return json.dumps(entry)


@pytest.mark.parametrize(
    ("corrupt", "reason"),
    [
        (_truncate, "JSONDecodeError"),
        (_drop_a_row, "'rows' is not a list of 2 per-instance rows"),
        (_another_key, "its key is not the key of the row"),
        (_no_number, "row 0 lacks a number"),
        (lambda text: "[]", "not a JSON object"),
    ],
)
def test_a_corrupted_file_is_reported_and_recomputed(tmp_path, solved, caplog, corrupt, reason):
    args, td = _args(tmp_path), _set(SET_A)
    first = pt.evaluate("swarm", 1.0, td, args, set_name="tiny_n2")
    (path,) = (tmp_path / "rc").iterdir()
    path.write_text(corrupt(path.read_text()))
    with caplog.at_level(logging.WARNING, logger="benchmarks.paper_tables"):
        again = pt.evaluate("swarm", 1.0, td, args, set_name="tiny_n2")
    assert solved == ["swarm", "swarm"] and "cached" not in again  # recomputed, not used
    (warning,) = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert str(path) in warning.getMessage() and reason in warning.getMessage()
    assert again["rows"][0]["makespan"] == first["rows"][0]["makespan"]
    assert "cached" in pt.evaluate("swarm", 1.0, td, args, set_name="tiny_n2")  # rewritten
    assert solved == ["swarm", "swarm"] and [p.name for p in (tmp_path / "rc").iterdir()] == [
        path.name
    ]


def test_cache_note_names_the_cached_rows_and_their_origin():
    def measured(t, machine="box"):
        return {"time": t, "machine": machine, "revision": "abc", "workers": 2, "file": "f"}

    records = [
        {"key": "(32, 10)", "row": "mfceq", "solver": "mfceq", "param": 0.5},
        {"key": "(32, 10)", "row": "spp", "solver": "spp", "param": 0.5, "cached": measured("t1")},
        {"key": "(32, 10)", "row": "swarm", "solver": "swarm", "param": 1.0,
         "cached": measured("t2")},
        {"key": "(32, 20)", "row": "swarm", "solver": "swarm", "param": 1.0,
         "cached": measured("t3", "other")},
    ]  # fmt: skip
    note = pt.cache_note(records)
    assert note[1].startswith("**3 of the 4 rows came from the results cache**")
    assert "their runtime column" in note[1]
    assert note[3:] == [
        "- measured on box, maif revision abc, 2 worker(s): (32, 10) SPP (lam 0.5) at t1; "
        "(32, 10) SWARM (w 1) at t2.",
        "- measured on other, maif revision abc, 2 worker(s): (32, 20) SWARM (w 1) at t3.",
    ]
    assert pt.cache_note(records[:1]) == []


def _table_rows(md: str) -> list[str]:
    return [ln for ln in md.splitlines() if ln.startswith("|")]


@pytest.mark.slow
def test_main_caches_rows_across_runs(tmp_path, caplog):
    """fig4_small on 2 instances with the shipped model and two planners: the second run
    loads every row (same table), a new planner time limit recomputes only the planner rows,
    ``--no-results-cache`` neither reads nor writes the cache."""
    rc = tmp_path / "rc"
    args = ["--groups", "fig4_small", "--num", "2", "--workers", "1", "--time-limit", "60"]
    args += ["--sweep", "mfceq=0.5", "--sweep", "spp=", "--sweep", "swarm=1.0,1.1"]
    args += ["--sweep", "jsa=1.0", "--cache", str(tmp_path / "sets")]
    md = {}
    for run, extra in (
        ("first", []),
        ("second", []),
        ("limit", ["--time-limit", "50"]),
    ):
        caplog.clear()
        with caplog.at_level(logging.INFO, logger="benchmarks.paper_tables"):
            out = tmp_path / run
            assert pt.main([*args, *extra, "--out", str(out), "--results-cache", str(rc)]) == 0
        md[run] = (out / "paper_fig4_small.md").read_text()
        md[run + "_log"] = caplog.text
    assert len(list(rc.iterdir())) == 4 + 3  # one file per row; the planners' rows again
    assert "from the results cache" not in md["first"] and "cached:" not in md["first_log"]
    assert _table_rows(md["second"]) == _table_rows(md["first"])  # runtime column included
    assert "**4 of the 4 rows came from the results cache**" in md["second"]
    assert md["second_log"].count("cached: ") == 4
    assert "**1 of the 4 rows came from the results cache**" in md["limit"]
    assert "MFC-EQ (lam 0.5) at 20" in md["limit"]  # the ISO time follows
    assert _table_rows(md["limit"])[2] == _table_rows(md["first"])[2]  # the MFC-EQ row

    fresh = tmp_path / "rc_unused"
    off = [*args, "--out", str(tmp_path / "off"), "--results-cache", str(fresh)]
    assert pt.main([*off, "--no-results-cache"]) == 0
    assert not fresh.exists()
    assert "from the results cache" not in (tmp_path / "off" / "paper_fig4_small.md").read_text()


def test_the_results_cache_must_be_a_directory(tmp_path, capsys):
    path = tmp_path / "file"
    path.write_text("not a directory")
    with pytest.raises(SystemExit) as err:
        pt.main(["--results-cache", str(path), "--out", str(tmp_path / "out")])
    assert err.value.code == 2
    assert f"--results-cache {path} is not a directory" in capsys.readouterr().err
    assert path.read_text() == "not a directory" and not (tmp_path / "out").exists()


def record_file(record: dict) -> str:
    return (record.get("cached") or record["stored"])["file"]


def test_imported_rows_serve_a_run_with_an_empty_cache(tmp_path, solved, caplog):
    """A row of an earlier ``--json`` dump (computed, so ``stored``; or loaded, so ``cached``)
    is taken where its key's file is asked for, keeps its origin, and is written to the new
    cache; a row of another key is computed."""
    td = _set(SET_A)
    first = pt.evaluate("swarm", 1.0, td, _args(tmp_path), set_name="tiny_n2")
    assert first["stored"]["file"].endswith(".json") and first["stored"]["machine"] == "box"
    loaded = pt.evaluate("swarm", 1.0, td, _args(tmp_path), set_name="tiny_n2")
    for n, record in enumerate((first, loaded)):
        fresh = pt.ResultsCache(tmp_path / f"rc{n}", {**ORIGIN, "machine": "new"})
        dump = json.loads(json.dumps([record], default=str))
        assert fresh.import_records(dump, "raw.json") == 1
        args = _args(tmp_path, row_cache=fresh)
        with caplog.at_level(logging.INFO, logger="benchmarks.paper_tables"):
            again = pt.evaluate("swarm", 1.0, td, args, set_name="tiny_n2")
        assert solved == ["swarm"]  # taken from the dump, not computed
        assert again["cached"]["machine"] == "box"  # where it was measured, not "new"
        assert again["cached"]["time"] == first["stored"]["time"]
        assert again["rows"] == first["rows"] and again["summary"] == first["summary"]
        assert "imported from raw.json" in caplog.text
        assert [p.name for p in (tmp_path / f"rc{n}").iterdir()] == [Path(record_file(first)).name]
    pt.evaluate("swarm", 1.1, td, args, set_name="tiny_n2")
    assert solved == ["swarm", "swarm"]


def test_an_imported_row_that_does_not_fit_is_reported_and_computed(tmp_path, solved, caplog):
    td = _set(SET_A)
    first = pt.evaluate("swarm", 1.0, td, _args(tmp_path), set_name="tiny_n2")
    broken = json.loads(json.dumps(first, default=str))
    broken["rows"].pop()
    fresh = pt.ResultsCache(tmp_path / "rc2", ORIGIN)
    fresh.import_records([broken], "raw.json")
    with caplog.at_level(logging.WARNING, logger="benchmarks.paper_tables"):
        again = pt.evaluate("swarm", 1.0, td, _args(tmp_path, row_cache=fresh), set_name="tiny_n2")
    assert solved == ["swarm", "swarm"] and "cached" not in again
    (warning,) = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert "raw.json" in warning.getMessage()
    assert "'rows' is not a list of 2 per-instance rows" in warning.getMessage()
    with pytest.raises(ValueError, match="raw.json: not a list of row records"):
        fresh.import_records({"rows": []}, "raw.json")


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--import-results", "MISSING"], "--import-results MISSING"),
        (["--import-results", "DICT"], "not a list of row records"),
        (["--import-results", "DICT", "--no-results-cache"], "drop --no-results-cache"),
    ],
)
def test_import_results_errors_name_the_file(tmp_path, capsys, extra, message):
    dump = tmp_path / "dump.json"
    dump.write_text("{}")
    names = {"MISSING": str(tmp_path / "missing.json"), "DICT": str(dump)}
    argv = [names.get(a, a) for a in extra]
    with pytest.raises(SystemExit) as err:
        pt.main([*argv, "--out", str(tmp_path / "out"), "--results-cache", str(tmp_path / "rc")])
    assert err.value.code == 2
    assert message.replace("MISSING", names["MISSING"]) in capsys.readouterr().err
    assert not (tmp_path / "out").exists() and not (tmp_path / "rc").exists()
