"""benchmarks/gpu_check.sh --cpu: the GPU check runs end to end on tiny CPU sizes."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "benchmarks" / "gpu_check.sh"

pytest.importorskip("numba")


@pytest.mark.slow
def test_gpu_check_cpu_writes_a_passing_report(tmp_path):
    env = {
        **os.environ,
        "PYTHON": sys.executable,
        "OMP_NUM_THREADS": "1",
        "PYTHONPATH": str(ROOT / "src"),
    }
    proc = subprocess.run(
        ["bash", str(SCRIPT), "--cpu", "--out", str(tmp_path), "--train-seconds", "240"],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    report = tmp_path / "gpu_check.md"
    assert report.is_file(), proc.stderr[-3000:]
    text = report.read_text()
    assert proc.returncode == 0, text + proc.stderr[-3000:]
    assert "FAILED" not in text
    for title in (
        "torchrl's compiled ops: ok",
        "torch backend on the device vs numba on CPU: ok",
        "env throughput (backend torch): ok",
        "learner updates/s: ok",
        "maif train experiment=smoke: ok",
    ):
        assert title in text
    assert "torch " in text and "torchrl " in text  # says what it runs on
    assert (tmp_path / "train_run" / "checkpoints" / "last.pt").is_file()


def test_gpu_check_without_cuda_asks_for_cpu(tmp_path):
    import torch

    if torch.cuda.is_available():
        pytest.skip("a GPU is present")
    proc = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "gpu_check.py"), "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT / "src")},
        timeout=120,
    )
    assert proc.returncode == 2
    assert "--cpu" in proc.stderr


def test_compiled_ops_check_names_the_mismatch(monkeypatch):
    """A torchrl whose C++ extension does not load on this torch is a failed check that says
    what breaks and what to carry instead."""
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    import gpu_check

    ok, body = gpu_check.compiled_ops()
    assert ok, body
    monkeypatch.setitem(sys.modules, "torchrl._torchrl", None)  # import raises ImportError
    ok, body = gpu_check.compiled_ops()
    assert not ok
    assert "compiled ops do not load" in body and "buffer.prioritized=true fails" in body
