"""The per-instance time limit holds without the solver's cooperation, and a plan returned
after the limit is a ``timeout`` (the paper's protocol), in every mode of the runner."""

from __future__ import annotations

import time

import pytest

import maif.evaluation.runner as runner
from maif.evaluation.runner import run_solver
from maif.evaluation.solvers import make_solver
from tests.reliability._solvers import NAME, line_instances, register, run_bounded


@pytest.fixture
def short_guard(monkeypatch):
    # hard limit = time_limit_s + 0.3 s; workers are killed 0.3 s later (forked children
    # inherit the patched values)
    monkeypatch.setattr(runner, "HARD_LIMIT_SLACK_S", 0.3)
    monkeypatch.setattr(runner, "KILL_GRACE_S", 0.3, raising=False)
    monkeypatch.setattr(runner, "ALARM_REPEAT_S", 0.1, raising=False)


def _run(workers, n=3, **opts):
    def fn():
        register()
        t0 = time.monotonic()
        res = run_solver(
            make_solver(NAME, **opts), line_instances(n), workers=workers, progress=False
        )
        return (
            res.statuses,
            [p.status for p in res.plans],
            [p.message for p in res.plans],
            (time.monotonic() - t0),
        )

    return run_bounded(fn, timeout_s=60)


@pytest.mark.parametrize("workers", [1, 2])
@pytest.mark.parametrize("mode", ["swallow", "swallow_exc"])
def test_solver_swallowing_the_alarm_is_stopped(short_guard, workers, mode):
    statuses, status, messages, took = _run(workers, mode=mode, target=1, time_limit_s=0.05)
    assert status == ["solved", "timeout", "solved"]
    assert statuses == {"solved": 2, "timeout": 1}
    assert took < 30  # bounded (the guard is 0.65 s; generous for a loaded machine)


def test_in_process_solver_catching_exception_is_stopped(short_guard):
    # parallel=False keeps the solver in this process: the alarm is a BaseException, so
    # ``except Exception`` does not swallow it
    statuses, status, messages, took = _run(
        1, mode="swallow_exc", target=0, time_limit_s=0.05, parallel=False
    )
    assert status == ["timeout", "solved", "solved"]
    assert "hard time limit" in messages[0]


@pytest.mark.parametrize("workers, parallel", [(1, True), (2, True), (1, False)])
def test_plan_returned_after_the_limit_is_a_timeout(workers, parallel):
    statuses, status, messages, _ = _run(
        workers, mode="late", target=2, delay_s=0.3, time_limit_s=0.1, parallel=parallel
    )
    assert status == ["solved", "solved", "timeout"]
    assert "over the 0.1 s time limit" in messages[2]
    # without a limit the same late plan is solved
    statuses, *_ = _run(workers, mode="late", target=2, delay_s=0.3, parallel=parallel)
    assert statuses == {"solved": 3}
