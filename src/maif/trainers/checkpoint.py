"""Checkpoints of ``maif train``: written atomically, read with clear errors.

A checkpoint is one ``torch.save`` file holding the config, the loss (online and target
parameters, ``zeta``), the policy network, the optimizer, the schedules, the curriculum, the
counters and the learner's RNG states. The replay buffer, when asked for, is dumped next to it
(``<file>.buffer/``). Files are written to a temporary name and renamed, so a run killed while
saving keeps its previous checkpoint.

Example:
    >>> import tempfile, pathlib
    >>> from maif.trainers.checkpoint import read_checkpoint, write_checkpoint
    >>> tmp = tempfile.TemporaryDirectory()  # removed with the test
    >>> path = pathlib.Path(tmp.name) / "last.pt"
    >>> _ = write_checkpoint({"config": {}, "counters": {"iteration": 3}}, path)
    >>> read_checkpoint(path)["counters"]["iteration"]
    3
"""

from __future__ import annotations

import os
import random
from pathlib import Path

import numpy as np
import torch

__all__ = [
    "FORMAT_VERSION",
    "read_checkpoint",
    "resolve_checkpoint",
    "rng_state",
    "set_rng_state",
    "write_checkpoint",
]

FORMAT_VERSION = 1
_REQUIRED = ("config", "counters")


def write_checkpoint(state: dict, path: str | Path) -> Path:
    """Write ``state`` (plus the format version) to ``path`` atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save({"maif_checkpoint": FORMAT_VERSION, **state}, tmp)
    os.replace(tmp, path)
    return path


def resolve_checkpoint(path: str | Path) -> Path:
    """A checkpoint file, or the ``checkpoints/last.pt`` of a run directory."""
    path = Path(path)
    if path.is_dir():
        for cand in (path / "checkpoints" / "last.pt", path / "last.pt"):
            if cand.is_file():
                return cand
        raise ValueError(f"run directory {str(path)!r} holds no checkpoints/last.pt")
    if not path.is_file():
        raise ValueError(f"checkpoint {str(path)!r} does not exist")
    return path


def read_checkpoint(path: str | Path) -> dict:
    """Load a checkpoint written by :func:`write_checkpoint`.

    Raises:
        ValueError: missing, truncated or corrupt file, or not a maif checkpoint.
    """
    path = resolve_checkpoint(path)
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:  # noqa: BLE001 - any failure means an unreadable file
        raise ValueError(f"checkpoint {str(path)!r} is corrupt or unreadable: {err}") from err
    if not isinstance(state, dict) or "maif_checkpoint" not in state:
        raise ValueError(f"{str(path)!r} is not a maif checkpoint")
    if state["maif_checkpoint"] != FORMAT_VERSION:
        raise ValueError(
            f"checkpoint {str(path)!r} has format {state['maif_checkpoint']}, this maif reads "
            f"{FORMAT_VERSION}"
        )
    missing = [k for k in _REQUIRED if k not in state]
    if missing:
        raise ValueError(f"checkpoint {str(path)!r} lacks {missing}")
    return state


def rng_state() -> dict:
    """The learner process's RNG states (torch, numpy, random)."""
    return {
        "torch": torch.get_rng_state(),
        "numpy": np.random.get_state(),
        "random": random.getstate(),
    }


def set_rng_state(state: dict) -> None:
    """Restore :func:`rng_state`."""
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["random"])
