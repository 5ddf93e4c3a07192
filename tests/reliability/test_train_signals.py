"""SIGINT / SIGTERM during ``maif train``: a checkpoint, exit 130 / 143, one line on how to
resume, and the run resumes from it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from maif.trainers.checkpoint import read_checkpoint
from maif.trainers.cli import train_main

SRC = str(Path(__file__).resolve().parents[2] / "src")


@pytest.mark.slow
@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_writes_a_checkpoint_and_says_how_to_resume(tmp_path, sig, code):
    run = tmp_path / "run"
    env = {**os.environ, "PYTHONPATH": SRC, "OMP_NUM_THREADS": "1"}
    args = [
        "experiment=smoke",
        f"out_dir={run}",
        "progress=false",
        "logger=none",
        "eval.every=0",
        "checkpoint_every=1",
        "collector.total_frames=10000000",
    ]
    proc = subprocess.Popen(
        [sys.executable, "-m", "maif.cli", "train", *args],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # as from a terminal: a shell without job control starts background jobs (and so
        # possibly this test) with SIGINT ignored, which the child would inherit
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        deadline = time.monotonic() + 240
        while not (run / "checkpoints" / "last.pt").exists():  # the first iteration is done
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no checkpoint within 240 s"
            time.sleep(0.2)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == code, err
    assert "Traceback" not in err, err
    last = [ln for ln in err.splitlines() if "checkpoint written to" in ln]
    assert len(last) == 1 and err.strip().splitlines()[-1] == last[0], err
    assert signal.Signals(sig).name in last[0]
    assert str(run / "checkpoints" / "last.pt") in last[0]
    assert f"maif train resume={run}" in last[0]
    counters = read_checkpoint(run)["counters"]
    assert counters["iteration"] >= 1
    assert not list((run / "checkpoints").glob("*.tmp"))
    # ... and the run continues from it
    more = f"collector.total_frames={counters['frames'] + 64}"
    assert train_main([f"resume={run}", more, "progress=false"]) == 0
    assert read_checkpoint(run)["counters"]["iteration"] == counters["iteration"] + 1
