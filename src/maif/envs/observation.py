"""Observation, message and mean-action builders of ``MAiFEnv`` (DESIGN §3).

The field of view of every agent is cut out of two padded maps with one ``gather`` each: a
per-agent static ``uint8`` map packing the four direction channels and the obstacles as bits
(built at reset by the bit-packed BFS of :mod:`maif.envs.bitbfs`), and a per-env occupancy
map of the agents, rebuilt each step.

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

from maif.envs.bitbfs import direction_bits, direction_bits_and_distance

__all__ = [
    "NUM_CHANNELS",
    "static_layers",
    "static_layers_and_distance",
    "occupancy",
    "field_of_view",
    "relative_positions",
    "mean_actions",
    "offsets",
]

NUM_CHANNELS = 6
_OBSTACLE_BIT = 4


def static_layers(grid: torch.Tensor, goals: torch.Tensor, pad: int) -> torch.Tensor:
    """Per-agent static map ``uint8 [B, M, H + 2 pad, W + 2 pad]`` packed as bits.

    Bits 0-3: the direction channels (up, down, left, right) of the agent's goal BFS; bit 4:
    obstacle. Outside the map every cell is an obstacle with no direction. Computed once per
    reset (and at a formation switch) by the bit-packed BFS, so a step only gathers windows.

    Args:
        grid: ``[B, H, W]`` bool obstacles.
        goals: ``[B, M, 2]`` goal cells.
        pad: padding, ``fov // 2``.
    """
    bits = direction_bits(grid, goals)
    bits |= (grid.to(torch.uint8) << _OBSTACLE_BIT)[:, None]
    return F.pad(bits, (pad, pad, pad, pad), value=1 << _OBSTACLE_BIT)


def static_layers_and_distance(
    grid: torch.Tensor, goals: torch.Tensor, pad: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`static_layers` and, from the same BFS, the goal distance maps ``int32
    [B, M, H, W]`` (unpadded; ``-1`` on obstacles and cells that cannot reach the goal)."""
    bits, dist = direction_bits_and_distance(grid, goals)
    bits |= (grid.to(torch.uint8) << _OBSTACLE_BIT)[:, None]
    return F.pad(bits, (pad, pad, pad, pad), value=1 << _OBSTACLE_BIT), dist


def occupancy(pos: torch.Tensor, shape: tuple[int, int], pad: int) -> torch.Tensor:
    """``uint8 [B, H + 2 pad, W + 2 pad]``: 1 on the cells of agents (unpadded ``pos``)."""
    B = pos.shape[0]
    Hp, Wp = shape[0] + 2 * pad, shape[1] + 2 * pad
    occ = torch.zeros(B, Hp * Wp, dtype=torch.uint8, device=pos.device)
    occ.scatter_(1, (pos[..., 0] + pad) * Wp + pos[..., 1] + pad, 1)
    return occ.view(B, Hp, Wp)


def field_of_view(
    static: torch.Tensor, occ: torch.Tensor, pos: torch.Tensor, fov: int
) -> torch.Tensor:
    """The 6-channel observation ``uint8 [B, M, 6, fov, fov]``.

    Channels: other agents (own cell 0), obstacles (outside the map counts), and the four
    direction maps (up, down, left, right): 1 where that move lowers the distance to the
    agent's goal by one.

    Args:
        static: output of :func:`static_layers`, padded by ``fov // 2``.
        occ: output of :func:`occupancy`, padded the same.
        pos: ``[B, M, 2]`` unpadded positions.
        fov: odd field-of-view size.
    """
    B, M = pos.shape[:2]
    Wp = occ.shape[-1]
    k = torch.arange(fov, device=pos.device)
    idx = (pos[..., 0, None, None] + k[:, None]) * Wp + (pos[..., 1, None, None] + k)
    idx = idx.view(B, M, fov * fov)
    sw = static.reshape(B, M, -1).gather(2, idx).view(B, M, 1, fov, fov)
    aw = occ.view(B, -1).gather(1, idx.view(B, -1)).view(B, M, fov, fov)
    out = torch.empty(B, M, NUM_CHANNELS, fov, fov, dtype=torch.uint8, device=pos.device)
    torch.bitwise_right_shift(sw, _shifts(pos.device), out=out[:, :, 1:])
    out[:, :, 1:] &= 1
    out[:, :, 0] = aw
    c = fov // 2
    out[:, :, 0, c, c] = 0
    return out


_SHIFTS: dict[torch.device, torch.Tensor] = {}


def _shifts(device: torch.device) -> torch.Tensor:
    """Bit of channels 1..5 (obstacle, up, down, left, right) in the static map."""
    if device not in _SHIFTS:
        bits = [_OBSTACLE_BIT, 0, 1, 2, 3]
        _SHIFTS[device] = torch.tensor(bits, dtype=torch.uint8, device=device).view(1, 1, 5, 1, 1)
    return _SHIFTS[device]


def offsets(x: torch.Tensor) -> torch.Tensor:
    """Pairwise ``x^m - x^i`` at ``[b, i, m]``: ``[B, M, 2] -> [B, M, M, 2]`` float32."""
    x = x.to(torch.float32)
    return x[:, None, :, :] - x[:, :, None, :]


def relative_positions(pos: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
    """The message ``[B, M, M, 4]`` float32: ``(p^m - p^i, g^m - g^i)`` at ``[b, i, m]``."""
    return torch.cat([offsets(pos), offsets(goals)], dim=-1)


def mean_actions(pos_offsets: torch.Tensor, action_onehot: torch.Tensor, fov: int) -> torch.Tensor:
    """Mean one-hot action ``[B, M, 5]`` of the other agents inside each agent's field of view.

    Zeros for an agent with no neighbour.

    Args:
        pos_offsets: ``[B, M, M, 2]`` position offsets (:func:`offsets` of the positions).
        action_onehot: ``[B, M, 5]`` the actions just taken.
        fov: the field of view.
    """
    nb = (pos_offsets.abs().amax(-1) <= fov // 2).to(torch.float32)  # [B, M, M] Chebyshev
    nb.diagonal(dim1=1, dim2=2).zero_()
    count = nb.sum(-1, keepdim=True).clamp_(min=1.0)
    return torch.bmm(nb, action_onehot).div_(count)
