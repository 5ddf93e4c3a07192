"""An execution-time stall escape: where a team stalls, its agents sample at a higher temperature.

A decentralised greedy (or beta-50 Boltzmann) team stalls when an agent off its goal waits
behind agents that already sit on theirs: the seated agents' best action is to stay, the
waiting agent's is to wait, and nothing changes (the 30-agent failures of the shipped model:
``benchmarks/results/issue15_retrain/shield_diagnosis.txt``). :class:`StallEscape` is a rule
of execution, not of training: each step, every agent that is **off its goal and has not moved
for** ``patience`` **steps** ("stuck"), and every agent **on its goal 4-adjacent to a stuck
one**, draws its action from the same network's Boltzmann policy at a low inverse temperature,
``a ~ softmax(beta * omega^T Q)`` (``beta`` 2 by default, against the policy's 50), instead of
the policy's own action. Every other agent acts as the policy says. Letting only the stuck
agents sample helps little; the stall ends when a seated neighbour makes way (measured on two
validation sets, ``benchmarks/results/issue15_retrain/stall_escape_probe.txt``: 30 agents on
32 x 32, success 0.52 -> 0.90; on 64 x 64, 0.42 -> 0.86; the stuck agents alone: 0.62 /
0.36). It costs makespan (the sampled moves are detours) and is reported as a row of its own,
never as the pure policy's.

:func:`maif.solvers.rollout.policy_rollout` applies it with ``escape=StallEscape(...)``
(``maif evaluate solver=mfceq solver.escape=3 solver.escape_beta=2``); with the CS-PIBT shield
as well, the escaped action is the agent's first choice and the shield then removes the
collisions. The draws come from the rollout's seeded generator, so a seed gives the same paths.

Example:
    >>> import torch
    >>> from maif.solvers.escape import StallEscape
    >>> rule = StallEscape(patience=3)
    >>> positions = torch.tensor([[[0, 0], [0, 1], [5, 5]]])  # agent 0 waits beside agent 1
    >>> goals = torch.tensor([[[0, 2], [0, 1], [5, 5]]])  # 1 and 2 are on their goals
    >>> still = torch.tensor([[3, 9, 9]])  # steps each agent has not moved
    >>> rule.escaping(positions, goals, still).tolist()  # 0 is stuck, 1 is its seated neighbour
    [[True, True, False]]
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

__all__ = ["StallEscape", "make_escape"]


@dataclass(frozen=True)
class StallEscape:
    """The stall escape rule (module docstring).

    Attributes:
        patience: steps an agent off its goal must have stayed in its cell before it (and its
            seated neighbours) sample; an integer ``>= 1``.
        beta: inverse temperature of the escape's draws from ``softmax(beta * omega^T Q)``;
            ``> 0`` and finite (small = nearly uniform over the five actions).

    Raises:
        ValueError: ``patience`` not an integer ``>= 1``, or ``beta`` not a finite number
            ``> 0``.

    Example:
        >>> StallEscape()
        StallEscape(patience=3, beta=2.0)
        >>> StallEscape(patience=0)
        Traceback (most recent call last):
        ...
        ValueError: escape patience must be an integer >= 1, got 0
    """

    patience: int = 3
    beta: float = 2.0

    def __post_init__(self) -> None:
        patience = self.patience
        if isinstance(patience, bool) or not isinstance(patience, int) or patience < 1:
            raise ValueError(f"escape patience must be an integer >= 1, got {patience!r}")
        beta = self.beta
        if (
            isinstance(beta, bool)
            or not isinstance(beta, int | float)
            or not (math.isfinite(beta) and beta > 0)
        ):
            raise ValueError(f"escape beta must be a finite number > 0, got {beta!r}")
        object.__setattr__(self, "beta", float(beta))

    def escaping(
        self, positions: torch.Tensor, goals: torch.Tensor, still: torch.Tensor
    ) -> torch.Tensor:
        """Which agents sample this step: ``[B, M]`` bool.

        Args:
            positions: ``[B, M, 2]`` the agents' cells.
            goals: ``[B, M, 2]`` their current goals (after a formation switch, the new ones).
            still: ``[B, M]`` how many steps each agent has stayed in its cell.
        """
        on_goal = (positions == goals).all(-1)
        adjacent = (positions[:, :, None] - positions[:, None]).abs().sum(-1) == 1
        return self.stalled(on_goal, adjacent, still)

    def stalled(
        self, on_goal: torch.Tensor, adjacent: torch.Tensor, still: torch.Tensor
    ) -> torch.Tensor:
        """:meth:`escaping` from what each agent knows: ``[..., M]`` bool.

        Args:
            on_goal: ``[..., M]`` bool, the agent sits on its current goal.
            adjacent: ``[..., M, M]`` bool, agents ``i`` and ``j`` are 4-neighbours.
            still: ``[..., M]`` how many steps each agent has stayed in its cell.

        Example:
            >>> rule = StallEscape(patience=3)
            >>> adjacent = torch.tensor([[False, True], [True, False]])
            >>> rule.stalled(torch.tensor([False, True]), adjacent, torch.tensor([3, 0])).tolist()
            [True, True]
        """
        stuck = (still >= self.patience) & ~on_goal
        return stuck | (on_goal & (adjacent & stuck[..., None, :]).any(-1))

    def actions(
        self, action: torch.Tensor, scores: torch.Tensor, escaping: torch.Tensor
    ) -> torch.Tensor:
        """``action`` (one-hot ``[B, M, A]``) with the ``escaping`` agents' actions replaced by
        draws from ``softmax(beta * scores)`` (``scores``: ``[B, M, A]``, ``omega^T Q``); a new
        tensor, the input untouched."""
        out = action.clone()
        if bool(escaping.any()):
            logits = self.beta * scores[escaping].detach().to(torch.float32)
            drawn = torch.distributions.Categorical(logits=logits).sample()
            out[escaping] = torch.nn.functional.one_hot(drawn, action.shape[-1]).to(action)
        return out

    def apply(
        self,
        action: torch.Tensor,
        scores: torch.Tensor,
        positions: torch.Tensor,
        goals: torch.Tensor,
        still: torch.Tensor,
        frozen: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """One step of the rule: :meth:`actions` at :meth:`escaping` (the arguments of both),
        never for the agents of an env marked in ``frozen`` ``[B]`` (e.g. a finished one);
        ``action`` itself when nobody escapes, else a new tensor."""
        hot = self.escaping(positions, goals, still)
        if frozen is not None:
            hot &= ~frozen[:, None]
        return self.actions(action, scores, hot) if bool(hot.any()) else action


def make_escape(
    patience: int | None, beta: float = 2.0, name: str = "escape"
) -> StallEscape | None:
    """The rule for the solver options ``escape`` (its patience; ``None``: off) and
    ``escape_beta``, with errors that name the options.

    Example:
        >>> make_escape(None) is None, make_escape(4)
        (True, StallEscape(patience=4, beta=2.0))
        >>> make_escape(2.5, name="solver.escape")
        Traceback (most recent call last):
        ...
        ValueError: solver.escape: escape patience must be an integer >= 1, got 2.5
    """
    if patience is None:
        return None
    try:
        return StallEscape(patience, beta)
    except ValueError as err:
        raise ValueError(f"{name}: {err}") from None
