"""Observation, message and mean-action builders of ``MAiFEnv`` (DESIGN §3).

The field of view of every agent is cut out of padded maps with one ``gather`` per map: a
``uint8`` layer map (bit 0 agents, bit 1 obstacles; the padding is obstacle) and the padded
BFS distance maps of the agents' goals, from which the four direction channels follow by
comparing each cell with its neighbours.

Example:
    >>> import torch
    >>> from maif.envs.observation import relative_positions
    >>> relative_positions(torch.tensor([[[0, 0], [2, 1]]]), torch.tensor([[[5, 5], [5, 6]]]))[0, 0]
    tensor([[0., 0., 0., 0.],
            [2., 1., 0., 1.]])
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from maif.envs.bfs import UNREACHABLE

__all__ = [
    "NUM_CHANNELS",
    "pad_grid",
    "pad_distances",
    "layer_map",
    "field_of_view",
    "relative_positions",
    "mean_actions",
]

NUM_CHANNELS = 6


def pad_grid(grid: torch.Tensor, pad: int) -> torch.Tensor:
    """``[B, H, W]`` bool -> ``[B, H + 2 pad, W + 2 pad]`` with obstacles outside the map."""
    return F.pad(grid.to(torch.uint8), (pad, pad, pad, pad), value=1).bool()


def pad_distances(dist: torch.Tensor, pad: int) -> torch.Tensor:
    """``[B, M, H, W]`` distances -> padded with ``UNREACHABLE``."""
    return F.pad(dist, (pad, pad, pad, pad), value=UNREACHABLE)


def layer_map(grid_padded: torch.Tensor, pos: torch.Tensor, pad: int) -> torch.Tensor:
    """``uint8 [B, Hp, Wp]``: 2 on obstacles, 1 on agents (positions are unpadded)."""
    B, Hp, Wp = grid_padded.shape
    layer = grid_padded.to(torch.uint8) * 2
    flat = (pos[..., 0] + pad) * Wp + pos[..., 1] + pad
    layer.view(B, -1).scatter_(1, flat, 1)
    return layer


def field_of_view(
    layer: torch.Tensor, dist_padded: torch.Tensor, pos: torch.Tensor, fov: int
) -> torch.Tensor:
    """The 6-channel observation ``uint8 [B, M, 6, fov, fov]``.

    Channels: other agents (own cell 0), obstacles (outside the map counts), and the four
    direction maps (up, down, left, right): 1 where that move lowers the distance to the
    agent's goal by one.

    Args:
        layer: output of :func:`layer_map`, padded by ``fov // 2 + 1``.
        dist_padded: ``[B, M, Hp, Wp]`` distance maps padded by the same amount.
        pos: ``[B, M, 2]`` unpadded positions.
        fov: odd field-of-view size.
    """
    B, M = pos.shape[:2]
    Wp = layer.shape[-1]
    S = fov + 2  # one extra ring for the direction comparisons
    k = torch.arange(S, device=pos.device)
    rows = (pos[..., 0, None] + k)[..., :, None]  # [B, M, S, 1] (pad = fov // 2 + 1)
    cols = (pos[..., 1, None] + k)[..., None, :]  # [B, M, 1, S]
    idx = rows * Wp + cols  # [B, M, S, S]
    dw = dist_padded.reshape(B, M, -1).gather(2, idx.view(B, M, -1)).view(B, M, S, S)
    inner = idx[..., 1:-1, 1:-1].reshape(B, -1)
    lw = layer.view(B, -1).gather(1, inner).view(B, M, fov, fov)
    out = torch.empty(B, M, NUM_CHANNELS, fov, fov, dtype=torch.uint8, device=pos.device)
    out[:, :, 0] = lw & 1
    c = fov // 2
    out[:, :, 0, c, c] = 0
    out[:, :, 1] = lw >> 1
    center = dw[..., 1:-1, 1:-1]
    ok = center > 0
    target = center - 1
    out[:, :, 2] = (dw[..., :-2, 1:-1] == target) & ok
    out[:, :, 3] = (dw[..., 2:, 1:-1] == target) & ok
    out[:, :, 4] = (dw[..., 1:-1, :-2] == target) & ok
    out[:, :, 5] = (dw[..., 1:-1, 2:] == target) & ok
    return out


def relative_positions(pos: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
    """The message ``[B, M, M, 4]`` float32: ``(p^m - p^i, g^m - g^i)`` at ``[b, i, m]``."""
    p = pos[:, None, :, :] - pos[:, :, None, :]
    g = goals[:, None, :, :] - goals[:, :, None, :]
    return torch.cat([p, g], dim=-1).to(torch.float32)


def mean_actions(pos: torch.Tensor, action_onehot: torch.Tensor, fov: int) -> torch.Tensor:
    """Mean one-hot action ``[B, M, 5]`` of the other agents inside each agent's field of view.

    Zeros for an agent with no neighbour.
    """
    r = fov // 2
    d = (pos[:, None, :, :] - pos[:, :, None, :]).abs().amax(-1)  # [B, M, M] Chebyshev
    nb = d <= r
    nb.diagonal(dim1=1, dim2=2).fill_(False)
    nbf = nb.to(torch.float32)
    count = nbf.sum(-1, keepdim=True).clamp(min=1.0)
    return torch.bmm(nbf, action_onehot.to(torch.float32)) / count
