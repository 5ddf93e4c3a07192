"""``benchmarks/average_checkpoints.py``: the weight-space mean of checkpoints of one network."""

from __future__ import annotations

import sys

import pytest
import torch

from benchmarks import average_checkpoints as avg
from maif.solvers.learned import PACKAGED_CHECKPOINT
from maif.trainers.checkpoint import read_checkpoint


def test_the_mean_of_two_checkpoints_loads_as_a_solver(tmp_path, monkeypatch):
    state = read_checkpoint(PACKAGED_CHECKPOINT)
    shifted = {
        **state,
        "policy_network": {
            k: v + 1.0 if v.is_floating_point() else v for k, v in state["policy_network"].items()
        },
    }
    a, b = tmp_path / "a.pt", tmp_path / "b.pt"
    torch.save(state, a)
    torch.save(shifted, b)
    out = tmp_path / "mean.pt"
    monkeypatch.setattr(sys, "argv", ["average_checkpoints.py", str(out), str(a), str(b)])
    avg.main()
    mean = read_checkpoint(out)
    key = next(k for k, v in state["policy_network"].items() if v.is_floating_point())
    torch.testing.assert_close(mean["policy_network"][key], state["policy_network"][key] + 0.5)
    torch.testing.assert_close(mean["loss"]["zeta"], state["loss"]["zeta"])
    assert mean["averaged_from"] == [str(a), str(b)]
    assert mean["calibration"] == state["calibration"]  # the rest is the last checkpoint's
    # the inputs are unchanged, and the mean is a checkpoint the learned solver loads
    torch.testing.assert_close(
        read_checkpoint(b)["policy_network"][key], shifted["policy_network"][key]
    )
    from maif.solvers.learned import load_policy_network

    load_policy_network(out)


def test_other_networks_are_refused_naming_the_entry(tmp_path):
    state = read_checkpoint(PACKAGED_CHECKPOINT)
    key = next(iter(state["policy_network"]))
    other = {**state, "policy_network": {**state["policy_network"], key: torch.zeros(3)}}
    with pytest.raises(ValueError, match=rf"b: policy_network does not match the model: .*{key}"):
        avg.average_states([state, other], ["a", "b"])
    with pytest.raises(ValueError, match="no checkpoint to average"):
        avg.average_states([], [])
