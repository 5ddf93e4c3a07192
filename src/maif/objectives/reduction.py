"""Team reductions: how per-agent vector Q-values combine into the team's.

A reduction maps per-agent vector values ``[..., M, K]`` to team values ``[..., K]``. The paper
uses the plain sum ``sum_j Q(s^j, a^j, abar^j, omega)`` (:class:`TeamSum`); a mixing network can
be dropped in later with the same call signature. The envelope loss applies the reduction to the
online prediction, to the online selection of the envelope argmax and to the target bootstrap;
the reward is always summed over agents.
"""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["TeamSum", "TeamMean"]


class TeamSum(nn.Module):
    """``sum_j Q^j``: the team value of the paper's operator.

    Example:
        >>> TeamSum()(torch.ones(2, 3, 2)).tolist()
        [[3.0, 3.0], [3.0, 3.0]]
    """

    def forward(self, values: torch.Tensor) -> torch.Tensor:
        if values.ndim < 2:
            raise ValueError(f"team reduction needs [..., M, K], got {tuple(values.shape)}")
        return values.sum(-2)


class TeamMean(nn.Module):
    """``(1/M) sum_j Q^j`` (not the paper's; pair it with a reward scaled by ``1/M``).

    Example:
        >>> TeamMean()(torch.ones(2, 3, 2)).tolist()
        [[1.0, 1.0], [1.0, 1.0]]
    """

    def forward(self, values: torch.Tensor) -> torch.Tensor:
        if values.ndim < 2:
            raise ValueError(f"team reduction needs [..., M, K], got {tuple(values.shape)}")
        return values.mean(-2)
