"""Batched breadth-first distance maps on 4-neighbour grids.

All goals of all environments are expanded at once: the frontier is a boolean tensor
``[B, M, H, W]`` dilated by four shifted copies per round, so the work is one tensor op per
BFS layer (no Python loop over agents or environments).

Example:
    >>> import torch
    >>> from maif.envs.bfs import distance_maps
    >>> grid = torch.zeros(1, 3, 3, dtype=torch.bool); grid[0, 1, 1] = True
    >>> distance_maps(grid, torch.tensor([[[0, 0]]]))[0, 0].tolist()
    [[0, 1, 2], [1, -1, 3], [2, 3, 4]]
"""

from __future__ import annotations

import torch

__all__ = ["UNREACHABLE", "distance_maps", "direction_maps", "shift"]

#: Distance value of cells that cannot reach the goal (and of obstacles).
UNREACHABLE = -1


def shift(x: torch.Tensor, dr: int, dc: int, fill: bool | int = False) -> torch.Tensor:
    """``out[..., r, c] = x[..., r + dr, c + dc]`` with ``fill`` outside the map."""
    out = torch.full_like(x, fill)
    H, W = x.shape[-2:]
    rs_out = slice(max(0, -dr), H - max(0, dr))
    cs_out = slice(max(0, -dc), W - max(0, dc))
    rs_in = slice(max(0, dr), H - max(0, -dr))
    cs_in = slice(max(0, dc), W - max(0, -dc))
    out[..., rs_out, cs_out] = x[..., rs_in, cs_in]
    return out


def distance_maps(grid: torch.Tensor, sources: torch.Tensor) -> torch.Tensor:
    """Shortest-path distance from every source to every cell.

    Args:
        grid: ``[B, H, W]`` bool, ``True`` = obstacle.
        sources: ``[B, M, 2]`` int64 ``(row, col)`` cells (usually the goals); each must be a
            free cell on the map (checked by the callers that take user input).

    Returns:
        ``[B, M, H, W]`` int32, ``UNREACHABLE`` (-1) on obstacles and cells with no path.
    """
    if grid.ndim != 3 or sources.ndim != 3 or sources.shape[-1] != 2:
        raise ValueError(
            f"distance_maps needs grid [B, H, W] and sources [B, M, 2], got "
            f"{tuple(grid.shape)} and {tuple(sources.shape)}"
        )
    B, H, W = grid.shape
    M = sources.shape[1]
    free = ~grid[:, None]  # [B, 1, H, W]
    flat = sources[..., 0] * W + sources[..., 1]  # [B, M]
    frontier = torch.zeros(B, M, H * W, dtype=torch.bool, device=grid.device)
    frontier.scatter_(2, flat[..., None], True)
    frontier = frontier.view(B, M, H, W) & free
    visited = frontier.clone()
    dist = torch.full((B, M, H, W), UNREACHABLE, dtype=torch.int32, device=grid.device)
    dist.masked_fill_(frontier, 0)
    d = 0
    nb = torch.empty_like(frontier)
    while True:
        d += 1
        nb.zero_()
        nb[..., 1:, :] |= frontier[..., :-1, :]
        nb[..., :-1, :] |= frontier[..., 1:, :]
        nb[..., :, 1:] |= frontier[..., :, :-1]
        nb[..., :, :-1] |= frontier[..., :, 1:]
        frontier = nb & free & ~visited
        # one host sync every few layers keeps CUDA streams busy
        if d % 4 == 0 and not frontier.any():
            break
        visited |= frontier
        dist.masked_fill_(frontier, d)
    return dist


def direction_maps(dist: torch.Tensor) -> torch.Tensor:
    """The four shortest-path direction channels of distance maps.

    Channel k (up, down, left, right) is 1 at a reachable cell where moving in direction k
    lowers the distance by exactly one.

    Args:
        dist: ``[..., H, W]`` int distance maps (``UNREACHABLE`` outside).

    Returns:
        ``[..., 4, H, W]`` bool.
    """
    big = torch.iinfo(dist.dtype).max
    d = torch.where(dist < 0, big, dist)
    outs = []
    for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
        nb = shift(d, dr, dc, fill=big)
        outs.append((nb == d - 1) & (dist > 0))
    return torch.stack(outs, dim=-3)
