"""Suite-wide settings: one torch thread per test process (pytest -n 2 uses both cores) and
a fixed torch seed at the start of every test."""

from __future__ import annotations

import pytest
import torch

torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def _seed_torch():
    torch.manual_seed(0)
