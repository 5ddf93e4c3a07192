"""Small helpers shared by the reliability tests."""

from __future__ import annotations

import hashlib
from pathlib import Path

#: A one-batch smoke run: what the checkpoint and out_dir tests train.
TINY = [
    "experiment=smoke",
    "progress=false",
    "collector.total_frames=64",
    "eval.every=0",
]


def sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()
