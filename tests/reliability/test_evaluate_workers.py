"""A worker that dies (os._exit, segfault, OOM kill) never hangs the evaluation: its instance
is an ``error: worker died (exit code N)`` failure and the other instances are solved."""

from __future__ import annotations

import json

import pytest

from maif.data import save_instances
from maif.data.solutions import load_solutions
from maif.evaluation.cli import evaluate_main
from maif.evaluation.runner import run_solver
from maif.evaluation.solvers import make_solver
from tests.reliability._solvers import NAME, line_instances, register, run_bounded


def _run(mode, workers, time_limit_s=None, n=4, target=1):
    def fn():
        register()
        solver = make_solver(NAME, mode=mode, target=target, time_limit_s=time_limit_s)
        res = run_solver(solver, line_instances(n), workers=workers, progress=False)
        return (
            res.statuses,
            [p.status for p in res.plans],
            [p.message for p in res.plans],
            res.solutions["success"].tolist(),
            res.solutions["makespan"].tolist(),
        )

    return run_bounded(fn, timeout_s=60)


@pytest.mark.parametrize(
    "mode, code", [("exit", "exit code 3"), ("segv", "exit code -11"), ("oom", "exit code -9")]
)
def test_dead_worker_is_an_error_and_the_run_goes_on(mode, code):
    statuses, status, messages, success, makespan = _run(mode, workers=2)
    assert statuses == {"solved": 3, "error": 1}
    assert status == ["solved", "error", "solved", "solved"]
    assert messages[1].startswith(f"worker died ({code}")
    assert success == [True, False, True, True]
    assert makespan == [4, -1, 4, 4]


def test_every_worker_dying_still_finishes():
    # each instance kills its worker: all four are replaced in turn
    statuses, status, messages, *_ = _run("exit", workers=2, target=-1)
    assert statuses == {"error": 4}
    assert all(m == "worker died (exit code 3)" for m in messages)


def test_dead_worker_with_one_worker_and_a_time_limit():
    # with a time limit, workers=1 runs in one child process: its death is recorded too
    statuses, status, messages, success, _ = _run("exit", workers=1, time_limit_s=30.0)
    assert statuses == {"solved": 3, "error": 1}
    assert success == [True, False, True, True]


def test_cli_records_the_dead_worker(tmp_path):
    inst, out = tmp_path / "inst", tmp_path / "out"
    save_instances(line_instances(4), inst)

    def fn():
        register()
        return evaluate_main(
            [
                f"solver={NAME}",
                "solver.mode=segv",
                "solver.target=2",
                f"instances={inst}",
                f"out={out}",
                "workers=2",
                "progress=false",
                "solver.time_limit_s=30",
            ]
        )

    assert run_bounded(fn, timeout_s=60) == 0
    td, rows, summary = load_solutions(out)
    assert td["success"].tolist() == [True, True, False, True]
    assert rows[2]["success"] == 0.0 and rows[2]["makespan"] != rows[2]["makespan"]  # nan
    assert json.loads((out / "summary.json").read_text())["statuses"] == {"solved": 3, "error": 1}
