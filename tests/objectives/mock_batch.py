"""Mock MAiF transitions with exactly the keys of ``MAiFEnv`` + a collector (DESIGN §3)."""

from __future__ import annotations

import torch
from tensordict import TensorDict

A, K, FOV = 5, 2, 9


def agents_td(batch: tuple[int, ...], M: int, *, num_actions: int = A) -> TensorDict:
    """The agent group ``[*batch, M]`` of one time step."""
    rel = torch.randint(-6, 7, (*batch, M, M, 4)).float()
    eye = torch.eye(M, dtype=torch.bool).reshape(*([1] * len(batch)), M, M, 1)
    rel = torch.where(eye, torch.zeros_like(rel), rel)
    ma = torch.rand(*batch, M, num_actions)
    return TensorDict(
        {
            "observation": torch.randint(0, 2, (*batch, M, 6, FOV, FOV), dtype=torch.uint8),
            "relative_position": rel,
            "mean_action": ma / ma.sum(-1, keepdim=True),
        },
        [*batch, M],
    )


def make_transitions(
    B: int | tuple[int, ...] = 4,
    M: int = 3,
    *,
    num_actions: int = A,
    terminated: torch.Tensor | None = None,
    truncated: torch.Tensor | None = None,
) -> TensorDict:
    """A batch of transitions ``[*B]`` as a torchrl collector writes them."""
    batch = (B,) if isinstance(B, int) else tuple(B)
    lam = torch.rand(batch)
    if terminated is None:
        terminated = torch.zeros(*batch, 1, dtype=torch.bool)
    if truncated is None:
        truncated = torch.zeros(*batch, 1, dtype=torch.bool)
    done = terminated | truncated
    action = torch.nn.functional.one_hot(torch.randint(num_actions, (*batch, M)), num_actions)
    td = TensorDict(
        {
            "preference": torch.stack([lam, 1 - lam], -1),
            "done": torch.zeros(*batch, 1, dtype=torch.bool),
            "terminated": torch.zeros(*batch, 1, dtype=torch.bool),
            "truncated": torch.zeros(*batch, 1, dtype=torch.bool),
            "agents": agents_td(batch, M, num_actions=num_actions),
        },
        list(batch),
    )
    td["agents", "action"] = action
    td["agents", "done"] = torch.zeros(*batch, M, 1, dtype=torch.bool)
    td["agents", "terminated"] = torch.zeros(*batch, M, 1, dtype=torch.bool)
    nxt = TensorDict(
        {
            "preference": td["preference"].clone(),
            "done": done,
            "terminated": terminated,
            "truncated": truncated,
            "agents": agents_td(batch, M, num_actions=num_actions),
        },
        list(batch),
    )
    nxt["agents", "reward"] = torch.randn(*batch, M, K)
    nxt["agents", "done"] = done.unsqueeze(-2).expand(*batch, M, 1).clone()
    nxt["agents", "terminated"] = terminated.unsqueeze(-2).expand(*batch, M, 1).clone()
    td["next"] = nxt
    return td
