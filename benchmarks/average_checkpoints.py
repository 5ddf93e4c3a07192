"""Average the weights of several maif checkpoints of one run (stochastic weight averaging).

The online and target networks (``policy_network`` and the loss's parameters) become the
element-wise mean of the given checkpoints'; every other entry (config, counters, optimizer,
schedules, calibration) is the last checkpoint's, and ``averaged_from`` lists the sources. The
checkpoints must hold the same networks (same config.model: same keys and shapes), else
:func:`maif.trainers.checkpoint.check_state_dict`'s ``ValueError`` names the checkpoint and the
mismatching entries. Snapshots of one RL fine-tune move by more
between five minutes than legs differ (benchmarks/README.md, issue 15); the mean of nearby
snapshots is the weight-space average of Izmailov et al. (2018)::

    python3 benchmarks/average_checkpoints.py OUT.pt A.pt B.pt C.pt
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import torch

from maif.trainers.checkpoint import check_state_dict, read_checkpoint, write_checkpoint

log = logging.getLogger("average_checkpoints")

AVERAGED = ("policy_network", "loss")


def average_states(states: list[dict], names: list[str]) -> dict:
    """The last state with the float tensors of :data:`AVERAGED` replaced by their mean.

    Example:
        >>> a = {"policy_network": {"w": torch.zeros(2)}, "loss": {"zeta": torch.tensor(1.0)}}
        >>> b = {"policy_network": {"w": torch.ones(2)}, "loss": {"zeta": torch.tensor(1.0)}}
        >>> average_states([a, b], ["a", "b"])["policy_network"]["w"].tolist()
        [0.5, 0.5]
    """
    if not states:
        raise ValueError("no checkpoint to average")
    out = dict(states[-1])
    for entry in AVERAGED:
        first = states[0][entry]
        for state, name in zip(states[1:], names[1:], strict=True):
            accepted = f"Accepted: checkpoints of {names[0]}'s network (the same config.model)."
            check_state_dict(first, state[entry], f"{name}: {entry}", accepted)
        out[entry] = {
            key: torch.stack([s[entry][key] for s in states]).mean(0)
            if value.is_floating_point()
            else states[-1][entry][key]
            for key, value in first.items()
        }
    out["averaged_from"] = list(names)
    return out


def main() -> None:
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("out", type=Path)
    p.add_argument("checkpoints", type=Path, nargs="+")
    args = p.parse_args()
    if args.out in args.checkpoints:
        raise SystemExit(f"{args.out} is one of the inputs: write the average elsewhere")
    states = [read_checkpoint(c) for c in args.checkpoints]
    write_checkpoint(average_states(states, [str(c) for c in args.checkpoints]), args.out)
    log.info("wrote %s: the mean of %d checkpoints", args.out, len(states))


if __name__ == "__main__":
    main()
