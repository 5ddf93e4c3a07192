"""Finished instances survive a crash of ``maif evaluate``: they are journaled in
``.OUT.partial/`` and ``resume=true`` solves only the others, giving the same solution set as
an uninterrupted run."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

import maif
from maif.data import save_instances
from maif.data.solutions import METRIC_COLUMNS, load_solutions
from maif.evaluation.cli import evaluate_main
from tests.reliability._solvers import NAME, line_instances, register, solve_calls

N = 6


@pytest.fixture
def inst(tmp_path):
    register()
    d = tmp_path / "inst"
    save_instances(line_instances(N), d)
    return d


def _args(inst, out, log_dir, *extra):
    return [
        f"solver={NAME}",
        f"instances={inst}",
        f"out={out}",
        "progress=false",
        f"solver.log_dir={log_dir}",
        *extra,
    ]


def _same_sets(a: Path, b: Path) -> None:
    ta, ra, sa = load_solutions(a)
    tb, rb, sb = load_solutions(b)
    for key in ("paths", "success", "makespan"):
        assert torch.equal(ta[key], tb[key]), key
    cols = [c for c in METRIC_COLUMNS if c != "runtime_s"]
    np.testing.assert_array_equal(  # nan == nan here
        [[r[c] for c in cols] for r in ra], [[r[c] for c in cols] for r in rb]
    )
    assert sa["statuses"] == sb["statuses"] and sa["num_instances"] == sb["num_instances"]


def _journal(out: Path) -> Path:
    return out.parent / f".{out.name}.partial" / "journal.jsonl"


def _clear(log: Path) -> None:
    for p in log.glob("solve_*"):
        p.unlink()


def _evaluate_interrupted(args) -> int:
    try:
        return evaluate_main(args)
    except KeyboardInterrupt:
        pytest.fail("Ctrl-C escaped maif evaluate as a traceback")


def test_interrupted_run_resumes_where_it_stopped(inst, tmp_path):
    out, log = tmp_path / "sol", tmp_path / "log"
    log.mkdir()
    # in-process (no time limit); Ctrl-C while instance 3 is solved
    args = _args(
        inst, out, log, "solver.mode=interrupt", "solver.target=3", "solver.time_limit_s=null"
    )
    (log / "interrupt").touch()
    assert _evaluate_interrupted(args) == 130
    assert not out.exists()
    assert len(_journal(out).read_text().splitlines()) == 1 + 3  # header + instances 0..2
    with pytest.raises(ValueError, match="unfinished run.*resume=true"):
        evaluate_main(args)
    with pytest.raises(ValueError, match="another run"):  # other options: not the same run
        evaluate_main([*args, "solver.delay_s=0.01", "resume=true"])
    # a line torn by a kill is dropped (that instance is solved again)
    with open(_journal(out), "a") as fh:
        fh.write('{"index": 2, "status": "sol')
    lines = _journal(out).read_text().splitlines()
    _journal(out).write_text("\n".join(lines[:-2] + lines[-1:]))  # instance 2 only torn
    _clear(log)
    assert evaluate_main([*args, "resume=true"]) == 0
    assert solve_calls(log) == [2, 3, 4, 5]
    assert not _journal(out).parent.exists()
    ref, ref_log = tmp_path / "ref", tmp_path / "ref_log"
    ref_log.mkdir()
    assert evaluate_main(_args(inst, ref, ref_log, "solver.time_limit_s=null")) == 0
    _same_sets(out, ref)
    # overwrite=true discards an unfinished run instead of resuming it
    (log / "interrupt").touch()
    assert _evaluate_interrupted([*args, "overwrite=true"]) == 130
    _clear(log)
    assert evaluate_main([*args, "overwrite=true"]) == 0
    assert solve_calls(log) == list(range(N))


@pytest.mark.slow
def test_killed_process_resumes_with_the_same_result(inst, tmp_path):
    out, log = tmp_path / "sol", tmp_path / "log"
    log.mkdir()
    args = _args(inst, out, log, "solver.delay_s=0.3", "solver.time_limit_s=30", "workers=2")
    root = Path(__file__).resolve().parents[2]
    src = Path(maif.__file__).resolve().parents[1]
    code = (
        f"import sys; sys.path[:0] = [{str(src)!r}, {str(root)!r}]\n"
        "from tests.reliability._solvers import register; register()\n"
        f"from maif.cli import main; sys.exit(main(['evaluate', *{args!r}]))\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], start_new_session=True)
    journal = _journal(out)
    try:
        t0 = time.monotonic()
        while not (journal.exists() and len(journal.read_text().splitlines()) >= 1 + 2):
            assert proc.poll() is None, "the evaluation ended before it was killed"
            assert time.monotonic() - t0 < 120, "no instance was journaled"
            time.sleep(0.05)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert not out.exists()
    lines = [json.loads(ln) for ln in journal.read_text().splitlines()[1:]]
    finished = sorted(e["index"] for e in lines)
    assert 2 <= len(finished) < N
    for p in log.iterdir():
        p.unlink()
    assert evaluate_main([*args, "resume=true"]) == 0
    assert solve_calls(log) == sorted(set(range(N)) - set(finished))  # nothing solved twice
    assert not journal.parent.exists() and not (out / "journal.jsonl").exists()
    ref, ref_log = tmp_path / "ref", tmp_path / "ref_log"
    ref_log.mkdir()
    assert evaluate_main(_args(inst, ref, ref_log, "solver.time_limit_s=30", "workers=2")) == 0
    _same_sets(out, ref)
