"""``maif train out_dir=DIR`` never restarts silently over a run already in DIR."""

from __future__ import annotations

import pytest

from maif.trainers.cli import train_main
from tests.reliability.helpers import TINY, sha256


def _steps(run):
    (csv,) = run.glob("logs/*/scalars/train/episodes.csv")
    return [int(line.split(",")[0]) for line in csv.read_text().splitlines()]


@pytest.mark.slow
def test_a_fresh_run_refuses_an_out_dir_that_holds_a_run(tiny_run):
    last = tiny_run / "checkpoints" / "last.pt"
    before = (sha256(last), _steps(tiny_run))
    with pytest.raises(ValueError, match="already holds a run") as err:
        train_main([*TINY, f"out_dir={tiny_run}"])
    assert f"maif train resume={tiny_run}" in str(err.value) and "overwrite=true" in str(err.value)
    assert (sha256(last), _steps(tiny_run)) == before  # nothing restarted, nothing appended


@pytest.mark.slow
def test_overwrite_true_starts_afresh_without_duplicate_steps(tiny_run):
    (tiny_run / "notes.txt").write_text("mine")
    assert train_main([*TINY, f"out_dir={tiny_run}", "overwrite=true"]) == 0
    steps = _steps(tiny_run)
    assert steps == sorted(set(steps)) and steps  # one row per step, as after one run
    assert sorted(p.name for p in (tiny_run / "checkpoints").iterdir()) == ["last.pt"]
    assert (tiny_run / "notes.txt").read_text() == "mine"  # only the run's own outputs go


@pytest.mark.slow
def test_bad_overwrite_values_and_overwrite_with_resume(tiny_run):
    with pytest.raises(ValueError, match="overwrite must be true or false"):
        train_main([*TINY, f"out_dir={tiny_run}", "overwrite=yes please"])
    with pytest.raises(ValueError, match="cannot be combined with resume="):
        train_main([f"resume={tiny_run}", "overwrite=true"])
