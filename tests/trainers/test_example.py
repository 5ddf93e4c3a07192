"""The hand-built example loop learns: a short run beats an untrained network's greedy success."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "train_by_hand.py"


@pytest.mark.slow
def test_train_by_hand_example_learns():
    # measured (benchmarks/README.md): 0.31 after 8000 frames, 0.00 without updates
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")]),
    }
    out = subprocess.run(
        [sys.executable, str(EXAMPLE), "--frames", "8000", "--eval-episodes", "32"],
        capture_output=True,
        text=True,
        timeout=1200,
        check=False,
        env=env,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    match = re.search(r"final greedy success ([0-9.]+) over 32 instances", out.stderr)
    assert match, out.stderr[-2000:]
    assert float(match[1]) >= 0.1, out.stderr[-2000:]
