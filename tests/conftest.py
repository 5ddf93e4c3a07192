"""Suite-wide settings: one torch thread per test process (pytest -n 2 uses both cores), a
fixed torch seed at the start of every test, and a temporary home for the session so Ray
(``~/.ray``) and W&B (``~/.cache/wandb``, ``~/.config/wandb``) write nothing to the user's."""

from __future__ import annotations

import os

import pytest
import torch

torch.set_num_threads(1)

#: Environment variables pointed into the session's temporary home.
_HOME_VARS = {
    "HOME": "",
    "WANDB_DIR": "wandb",
    "WANDB_CACHE_DIR": ".cache/wandb",
    "WANDB_CONFIG_DIR": ".config/wandb",
    "WANDB_DATA_DIR": ".local/share/wandb",
    "WANDB_ARTIFACT_DIR": "wandb/artifacts",
}


@pytest.fixture(autouse=True, scope="session")
def _temporary_home(tmp_path_factory):
    home = tmp_path_factory.mktemp("home")
    saved = {k: os.environ.get(k) for k in _HOME_VARS}
    for key, sub in _HOME_VARS.items():
        path = home / sub
        path.mkdir(parents=True, exist_ok=True)
        os.environ[key] = str(path)
    yield home
    for key, value in saved.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value


@pytest.fixture(autouse=True)
def _seed_torch():
    torch.manual_seed(0)
