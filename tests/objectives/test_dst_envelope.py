"""Reduced deep-sea-treasure check of EnvelopeMeanFieldLoss against the env's known CCS.

The full run is ``benchmarks/deep_sea_treasure.py`` (results in benchmarks/results/learner.md).
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest
import torch

pytest.importorskip("mo_gymnasium")

MAX_GAP = 1.0
BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "deep_sea_treasure.py"


def _load_benchmark():
    spec = importlib.util.spec_from_file_location("dst_benchmark", BENCH)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses resolve annotations through sys.modules
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore")
def test_dst_recovers_the_ccs():
    """3,000 steps of the benchmark's default recipe (seed 0, one thread): most of the CCS.

    Deterministic: torch, numpy and the envs are seeded and the run uses one thread.
    """
    dst = _load_benchmark()
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        cfg = dst.Config(steps=3000, homotopy_steps=1500, seed=0)
        value_net, _ = dst.train(cfg)
        res = dst.evaluate(value_net, cfg)
    finally:
        torch.set_num_threads(n)
    assert res["num_ccs"] == 10 and res["num_reachable_on_grid"] == 10
    # the extremes (0.7 at one step, 23.7 at 19 steps) and most of the middle
    assert res["found"][0] and res["found"][-1]
    assert res["num_found"] >= 8
    # mean optimal utility over the 101 preferences is 5.56; a looping policy costs ~60
    assert res["mean_utility_gap"] < MAX_GAP
