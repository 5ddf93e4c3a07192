"""``benchmarks/q_drift.py``: vector Q-values of checkpoints on one fixed set of states."""

from __future__ import annotations

import copy
import logging

import pytest
import torch

from benchmarks import q_drift
from maif.data import save_instances
from maif.envs import InstanceGenerator
from maif.solvers.learned import PACKAGED_CHECKPOINT, load_policy_network


@pytest.fixture(scope="module")
def states():
    net, _ = load_policy_network(PACKAGED_CHECKPOINT)
    inst = InstanceGenerator(16, 3, 4, seed=0).sample(3)
    return net, q_drift.collect_states(inst, net, 0.8, steps=6, every=3)


def output_layer(net):
    layers = [m for m in net.modules() if isinstance(m, torch.nn.Linear)]
    assert layers[-1].out_features == 5 * 2 or layers[-1].out_features == 2
    return layers[-1]


def test_a_raised_formation_value_breaks_its_bound(states):
    net, s = states
    assert s.shape == (6,)  # two kept steps of three instances
    base = q_drift.drift_row(net, s, 0.8, grid=3)
    assert base["Q2"] < 0 and base["Q2>0"] < 0.5 and base["optimism"] >= 0
    raised = copy.deepcopy(net)
    out = output_layer(raised)
    with torch.no_grad():
        out.bias.view(-1, 2)[:, 1] += 100.0  # every action's Q2 up by 100
    row = q_drift.drift_row(raised, s, 0.8, grid=3)
    assert row["Q2>0"] == 1.0
    assert row["Q2"] == pytest.approx(base["Q2"] + 100.0, abs=0.5)  # same greedy actions
    assert row["Q1"] == pytest.approx(base["Q1"], abs=1e-4)


def test_main_prints_one_row_per_checkpoint(tmp_path, caplog):
    save_instances(InstanceGenerator(16, 3, 4, seed=1).sample(2), tmp_path / "set")
    ck = str(PACKAGED_CHECKPOINT)
    with caplog.at_level(logging.INFO, logger="q_drift"):
        rc = q_drift.main(
            [
                "--instances",
                str(tmp_path / "set"),
                "--steps",
                "4",
                "--every",
                "2",
                "--grid",
                "3",
                ck,
                ck,
            ]
        )
    assert rc == 0
    rows = [r.message for r in caplog.records if r.message.startswith(f"| {ck}")]
    assert len(rows) == 2 and rows[0] == rows[1]
    with pytest.raises(SystemExit):
        q_drift.main(["--instances", str(tmp_path / "set"), "--preference", "1.5", ck])
