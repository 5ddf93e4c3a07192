"""The hand-built example loop runs."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "train_by_hand.py"


@pytest.mark.slow
def test_train_by_hand_example_runs():
    out = subprocess.run(
        [sys.executable, str(EXAMPLE), "--frames", "384", "--warmup", "128"],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert "frames 384" in out.stderr
