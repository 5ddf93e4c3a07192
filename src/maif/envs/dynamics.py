"""Vectorised MAiF move resolution (DESIGN §1, "One step").

All environments and agents are resolved at once. Cells are addressed by a global id
``b * H * W + r * W + c`` so conflicts are found by sorting ``B * M`` ids rather than by
scanning the map; the only loop is over conflict-resolution rounds (a revert can free or block
another cell, so chains take several rounds, at most ``M``).

Example:
    >>> import torch
    >>> from maif.envs.dynamics import resolve_moves
    >>> grid = torch.zeros(1, 1, 3, dtype=torch.bool)
    >>> pos = torch.tensor([[[0, 0], [0, 1]]])
    >>> new, collided = resolve_moves(grid, pos, torch.tensor([[3, 2]]))  # a swap
    >>> new.tolist(), collided.tolist()
    ([[[0, 0], [0, 1]]], [[True, True]])
"""

from __future__ import annotations

import torch

__all__ = ["ACTION_DELTAS", "WAIT", "resolve_moves"]

#: index -> (d_row, d_col): up, down, left, right, wait.
ACTION_DELTAS = torch.tensor([[-1, 0], [1, 0], [0, -1], [0, 1], [0, 0]], dtype=torch.int64)
WAIT = 4


def resolve_moves(
    grid: torch.Tensor, pos: torch.Tensor, action: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Apply one joint step of the MAiF rules.

    1. A proposal off the map or onto an obstacle stays, collided.
    2. Two movers swapping cells both stay, collided.
    3. Until no cell is claimed twice: movers into a cell whose claimant stays there are
       reverted; else all but the lowest-index mover are reverted. Reverted agents collide.
    Following into a vacated cell and rotations of 3+ agents are legal.

    Args:
        grid: ``[B, H, W]`` bool obstacles.
        pos: ``[B, M, 2]`` int64 current positions (distinct free cells).
        action: ``[B, M]`` int64 action indices in ``0..4``.

    Returns:
        ``(new_pos [B, M, 2], collided [B, M] bool)``.
    """
    B, H, W = grid.shape
    M = pos.shape[1]
    dev = pos.device
    q = pos + ACTION_DELTAS.to(dev)[action]
    off = (q[..., 0] < 0) | (q[..., 0] >= H) | (q[..., 1] < 0) | (q[..., 1] >= W)
    qr, qc = q[..., 0].clamp(0, H - 1), q[..., 1].clamp(0, W - 1)
    barrier = torch.arange(B, device=dev)[:, None]
    collided = off | grid[barrier, qr, qc]
    base = barrier * (H * W)
    pcell = (base + pos[..., 0] * W + pos[..., 1]).reshape(-1)
    qcell = torch.where(collided, pos[..., 0] * W + pos[..., 1], qr * W + qc)
    qcell = (base + qcell).reshape(-1)
    collided = collided.reshape(-1)

    # 2. swaps: the agent standing on my target cell targets my cell, and both move
    moving = qcell != pcell
    order = pcell.argsort()
    sorted_p = pcell[order]
    k = torch.searchsorted(sorted_p, qcell).clamp(max=B * M - 1)
    occupant = order[k]
    has_occ = sorted_p[k] == qcell
    swap = moving & has_occ & (qcell[occupant] == pcell) & moving[occupant]
    qcell = torch.where(swap, pcell, qcell)
    collided |= swap

    # 3. vertex conflicts, resolved in rounds
    idx = torch.arange(M, device=dev).repeat(B)
    for _ in range(M + 1):
        moving = qcell != pcell
        cells, inv, count = torch.unique(qcell, return_inverse=True, return_counts=True)
        contested = count[inv] > 1
        if not bool((contested & moving).any()):
            break
        n = cells.shape[0]
        stayer = torch.zeros(n, dtype=torch.bool, device=dev).index_put_(
            (inv[~moving],), torch.tensor(True, device=dev)
        )
        first = torch.full((n,), M, dtype=idx.dtype, device=dev).scatter_reduce_(
            0, inv, torch.where(moving, idx, M), reduce="amin"
        )
        lose = moving & contested & (stayer[inv] | (first[inv] != idx))
        qcell = torch.where(lose, pcell, qcell)
        collided |= lose
    local = qcell % (H * W)
    new = torch.stack([local // W, local % W], dim=-1).view(B, M, 2)
    return new, collided.view(B, M)
