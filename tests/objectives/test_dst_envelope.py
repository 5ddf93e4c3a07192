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

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "deep_sea_treasure.py"


def _load_benchmark():
    spec = importlib.util.spec_from_file_location("dst_benchmark", BENCH)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses resolve annotations through sys.modules
    spec.loader.exec_module(mod)
    return mod


#: the evaluations the test scores: every 500 steps from 1,500 (the homotopy's end) to 3,000
EVAL_EVERY, FIRST_EVAL = 500, 1500
#: the share of the 101 preferences whose greedy return must be within 1.0 of the optimum
MIN_SHARE = 0.9


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore")
@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_dst_recovers_the_ccs(precision):
    """3,000 steps of the benchmark's default recipe (seed 0, one thread), in float32 and with
    the network in bfloat16 (``maif.modules.set_precision``): one of the evaluations at
    1,500 / 2,000 / 2,500 / 3,000 steps finds both extremes and at least 8 of the 10 CCS points,
    and gives at least 90 % of the preferences a return within 1.0 of their optimal utility.

    Why one of four evaluations, and a share rather than the mean gap: the greedy policy keeps
    a few preferences (4-14 of 101) on a wrong treasure or a loop, each ~20 off, and which
    ones moves from one evaluation to the next, so the mean gap swings between ~0.01 and ~3;
    which value the last evaluation has depends on the machine's float kernels (seed 0 at
    3,000 steps: 0.016 on the Intel Xeon of earlier sessions, 1.90 on an AMD EPYC with the same
    torch). Over seeds 0-5 on the EPYC, every run in both precisions has such an evaluation
    (benchmarks/README.md, "Envelope evidence"). Deterministic on one machine: torch, numpy and
    the envs are seeded and the run uses one thread.
    """
    dst = _load_benchmark()
    evals = []

    def score(step, value_net):
        if step >= FIRST_EVAL:
            evals.append((step, dst.evaluate(value_net, cfg)))

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        cfg = dst.Config(
            steps=3000, homotopy_steps=1500, seed=0, eval_every=EVAL_EVERY, precision=precision
        )
        dst.train(cfg, score)
    finally:
        torch.set_num_threads(n)
    assert [step for step, _ in evals] == [1500, 2000, 2500, 3000]
    res = evals[0][1]
    assert res["num_ccs"] == 10 and res["num_reachable_on_grid"] == 10
    # the extremes are 0.7 at one step and 23.7 at 19 steps
    seen = [
        (step, r["found"][0] and r["found"][-1], r["num_found"], round(r["share_within_1"], 2))
        for step, r in evals
    ]
    good = [row for row in seen if row[1] and row[2] >= 8 and row[3] >= MIN_SHARE]
    assert good, seen
