"""Outputs never overwrite inputs, never replace a non-empty directory without consent, and
appear atomically (a failure half-way leaves the previous set intact)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
import torch

import maif.data.solutions as solutions
from maif.data import load_instances, save_instances
from maif.data.cli import generate_main
from maif.data.solutions import load_solutions, make_solution_set, save_solutions
from maif.evaluation.cli import evaluate_main
from tests.reliability._solvers import line_instances


def _digest(d: Path) -> dict[str, str]:
    return {
        str(p.relative_to(d)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(d.rglob("*"))
        if p.is_file()
    }


def _siblings(d: Path) -> list[str]:
    return sorted(p.name for p in d.parent.iterdir() if p.name.startswith(f".{d.name}."))


@pytest.fixture
def inst(tmp_path):
    d = tmp_path / "inst"
    save_instances(line_instances(3), d)
    return d


def _evaluate(inst, out, *extra):
    return evaluate_main(
        [
            "solver=spp",
            "solver.lam=1.0",
            f"instances={inst}",
            f"out={out}",
            "progress=false",
            *extra,
        ]
    )


@pytest.mark.parametrize(
    "where, relation",
    [(".", "is the input"), ("./sub", "lies inside the input"), ("..", "contains the input")],
)
def test_evaluate_refuses_to_write_into_its_input(inst, where, relation):
    before = _digest(inst)
    out = (inst / where).resolve()
    for extra in ([], ["overwrite=true"]):  # consent to overwrite does not cover an input
        with pytest.raises(ValueError, match=relation) as err:
            _evaluate(inst, out, *extra)
        assert str(out) in str(err.value) and str(inst) in str(err.value)
    assert _digest(inst) == before
    assert load_instances(inst).batch_size[0] == 3


def test_second_evaluate_needs_overwrite_and_replaces_atomically(inst, tmp_path):
    out = tmp_path / "sol"
    assert _evaluate(inst, out) == 0
    first = _digest(out)
    with pytest.raises(ValueError, match="not empty.*overwrite=true"):
        _evaluate(inst, out, "solver.lam=0.5")
    assert _digest(out) == first
    assert _evaluate(inst, out, "overwrite=true") == 0
    td, rows, summary = load_solutions(out)
    assert td["success"].tolist() == [True, True, True]
    assert _siblings(out) == []  # no staging or old copy left behind


def test_generate_refuses_a_non_empty_out(inst, tmp_path):
    sol = tmp_path / "sol"
    assert _evaluate(inst, sol) == 0
    before = _digest(sol)
    args = [
        "--map-size",
        "8",
        "--formation-size",
        "2",
        "--agents",
        "2",
        "--num",
        "2",
        "--out",
        str(sol),
    ]
    with pytest.raises(ValueError, match="not empty.*overwrite=true"):
        generate_main(args)
    assert _digest(sol) == before
    load_solutions(sol)
    assert generate_main([*args, "--overwrite"]) == 0
    assert load_instances(sol).batch_size[0] == 2
    assert not (sol / "metrics.csv").exists()  # replaced whole, not merged
    assert _siblings(sol) == []


def _solution_set(n, makespan):
    paths = [torch.zeros(1, makespan + 1, 2, dtype=torch.int64) for _ in range(n)]
    td = make_solution_set(paths, 1, [makespan] * n, [0.1] * n)
    rows = [{"success": 1.0, "makespan": float(makespan), "runtime_s": 0.1}] * n
    return td, rows


def test_save_solutions_failing_half_way_keeps_the_previous_set(tmp_path, monkeypatch):
    d = tmp_path / "sol"
    old_td, old_rows = _solution_set(3, 2)
    save_solutions(old_td, d, old_rows)
    before = _digest(d)

    def boom(row):  # called while metrics.csv is written, after the memmap
        raise OSError("disk full")

    monkeypatch.setattr(solutions, "_row", boom)
    new_td, new_rows = _solution_set(5, 4)
    with pytest.raises(OSError, match="disk full"):
        save_solutions(new_td, d, new_rows, overwrite=True)
    assert _digest(d) == before
    td, rows, _ = load_solutions(d)
    assert td.batch_size[0] == 3 and td["makespan"].tolist() == [2, 2, 2]
    assert _siblings(d) == []
    monkeypatch.undo()
    with pytest.raises(ValueError, match="not empty"):
        save_solutions(new_td, d, new_rows)
    save_solutions(new_td, d, new_rows, overwrite=True)
    assert load_solutions(d)[0]["makespan"].tolist() == [4] * 5


def test_evaluate_failing_while_writing_keeps_the_previous_set(inst, tmp_path, monkeypatch):
    out = tmp_path / "sol"
    assert _evaluate(inst, out) == 0
    before = _digest(out)
    monkeypatch.setattr(solutions, "_row", lambda row: (_ for _ in ()).throw(OSError("full")))
    with pytest.raises(OSError, match="full"):
        _evaluate(inst, out, "overwrite=true")
    assert _digest(out) == before
    load_solutions(out)


def test_interrupted_replacement_is_restored(tmp_path):
    from maif.data.output import prepare_output_dir

    d = tmp_path / "sol"
    td, rows = _solution_set(2, 3)
    save_solutions(td, d, rows)
    before = _digest(d)
    # a kill between the two renames of a commit: the old set moved aside, the new not in place
    d.rename(tmp_path / ".sol.old-0123abcd")
    staging = prepare_output_dir(d, overwrite=True)
    staging.abort()
    assert _digest(d) == before and _siblings(d) == []


def test_prepare_output_dir_rules(tmp_path):
    from maif.data.output import prepare_output_dir

    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(ValueError, match="not a directory"):
        prepare_output_dir(f)
    empty = tmp_path / "empty"
    empty.mkdir()
    with prepare_output_dir(empty) as staging:
        (staging.tmp / "a").write_text("a")
        staging.commit()
    assert (empty / "a").read_text() == "a"
    with pytest.raises(RuntimeError), prepare_output_dir(tmp_path / "new") as staging:
        raise RuntimeError("writer failed")
    assert not (tmp_path / "new").exists() and _siblings(tmp_path / "new") == []
