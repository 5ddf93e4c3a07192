"""``benchmarks/train_throughput.py``: the compiled learner traces whole, agrees with eager."""

from __future__ import annotations

import argparse
import time

import torch
from torch._dynamo.utils import counters

from benchmarks import train_throughput as tt
from maif.trainers import load_config


def test_compiled_networks_trace_whole_and_match_eager():
    cfg = load_config(["experiment=smoke"])
    data = tt.make_batch(cfg, 4, 3, 12)
    torch.manual_seed(0)
    eager = tt.make_learner(cfg, "fp32")[0]
    torch.manual_seed(0)
    compiled = tt.make_learner(cfg, "fp32")[0]
    # aot_eager: dynamo + AOTAutograd without inductor's codegen (seconds, not minutes);
    # fullgraph=True raises on any graph break in the encoder or the head
    torch._dynamo.reset()
    counters.clear()
    tt.compile_network(compiled, backend="aot_eager")
    results = []
    for loss in (eager, compiled):
        for _ in range(2):  # the second call must reuse the graphs
            torch.manual_seed(1)  # the same sampled preferences
            out = loss(data.clone())
            (out["loss_a"] + out["loss_b"]).backward()
        grads = [p.grad.clone() for p in loss.value_network_params.values(True, True)]
        results.append((out["loss_a"].detach(), grads))
    (la_e, g_e), (la_c, g_c) = results
    # the same aten ops in the same order: float32 agreement to rounding
    torch.testing.assert_close(la_c, la_e, rtol=1e-5, atol=1e-6)
    assert len(g_e) == len(g_c) > 0
    for a, b in zip(g_e, g_c, strict=True):
        torch.testing.assert_close(b, a, rtol=1e-5, atol=1e-6)
    # encoder and head, each with and without gradients; no recompile on the second step
    # nor when the loss swaps the target parameters in
    assert counters["stats"]["unique_graphs"] == 4
    torch._dynamo.reset()


def test_learner_section_reports_every_variant_on_the_cpu_clock():
    cfg = load_config(["experiment=smoke"])
    res = tt.learner_section(cfg, 4, 3, 12, 1, 1, ("before", "fp32"), clock=time.thread_time)
    assert list(res) == ["before", "fp32"]
    for rate, flops, first in res.values():
        assert rate > 0 and flops > 0 and first > 0
    assert res["before"][1] > res["fp32"][1]  # the split head saves FLOPs


def test_collection_report_gives_each_size_its_ratio_to_the_first(capsys):
    args = argparse.Namespace(
        experiment="smoke",
        num_envs=[2, 4],
        collectors=[1],
        precisions=["fp32"],
        frames=16,
        repeats=1,
        set=[],
        level=None,
        checkpoint=None,
    )
    tt.collection_report(args)
    rows = [
        r
        for r in capsys.readouterr().out.splitlines()
        if r.startswith("| 2 |") or r.startswith("| 4 |")
    ]
    assert len(rows) == 2
    cells = [[c.strip() for c in r.strip("|").split("|")] for r in rows]
    assert cells[0][:3] == ["2", "1", "fp32"] and cells[0][-1] == "1.00"
    assert cells[1][:3] == ["4", "1", "fp32"] and float(cells[1][-1]) > 0
    assert float(cells[1][3].replace(",", "")) > 0


def test_collection_report_with_a_trained_network_at_a_level(capsys):
    from maif.solvers.learned import PACKAGED_CHECKPOINT

    args = argparse.Namespace(
        experiment="smoke",
        num_envs=[2],
        collectors=[1],
        precisions=["fp32"],
        frames=8,
        repeats=1,
        set=["exploration.eps_init=0.2", "exploration.eps_end=0.2"],
        level=[12, 3],
        checkpoint=str(PACKAGED_CHECKPOINT),
    )
    tt.collection_report(args)
    out = capsys.readouterr().out
    assert "12x12, 3 agents" in out and f"the network of {PACKAGED_CHECKPOINT}" in out
    assert "exploration.eps_init=0.2" in out
    row = [r for r in out.splitlines() if r.startswith("| 2 |")]
    assert len(row) == 1 and float(row[0].split("|")[4].replace(",", "")) > 0
