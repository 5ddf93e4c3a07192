"""Bit-packed batched BFS: the direction channels and reachability without distance maps.

Each map row is packed into ``ceil(W / 64)`` int64 words (right shifts mask off the sign
extension), and a BFS layer of all ``B x M`` searches is a handful of word-wide
shifts, ors and ands on ``[B, M, H, words]`` — about 60x less memory traffic than a bool frontier.

The observation needs only, for every cell, which moves lower the goal distance by one. A cell
first reached in layer ``d`` has exactly its neighbours from layer ``d - 1`` at distance
``d - 1``, so direction plane ``k`` gains ``frontier_d & shift_k(frontier_{d-1})`` at each layer:
the distances themselves are never materialised.

On the CPU (with numba) the public functions below run the compiled queue BFS of
:mod:`maif.envs._numba_bfs` instead, which gives the same results: an env there reloads only
the few instances that just finished, a batch too small for the layer-wise tensor ops to pay
their per-call overhead (16.5 ms vs 0.4 ms for one 32x32 instance of 10 agents, 1 thread).

Example:
    >>> import torch
    >>> from maif.envs.bitbfs import direction_planes
    >>> grid = torch.zeros(1, 1, 3, dtype=torch.bool)
    >>> direction_planes(grid, torch.tensor([[[0, 2]]]))[0, 0, 3].int().tolist()  # "right"
    [[1, 1, 0]]
"""

from __future__ import annotations

import torch

from maif.envs._numba_bfs import HAVE_NUMBA, bits_and_distance_kernel, reachable_kernel

__all__ = [
    "WORD_BITS",
    "direction_bits",
    "direction_bits_and_distance",
    "direction_planes",
    "pack",
    "reachable",
    "unpack",
]

WORD_BITS = 64
_LOW63 = (1 << 63) - 1  # clears the sign bit that an arithmetic right shift copies in


def pack(x: torch.Tensor) -> torch.Tensor:
    """``[..., W]`` bool -> ``[..., ceil(W / 64)]`` int64 bit words (bit ``c % 64`` of word
    ``c // 64`` is column ``c``; bit 63 is the sign bit)."""
    W = x.shape[-1]
    nw = -(-W // WORD_BITS)
    pad = nw * WORD_BITS - W
    if pad:
        x = torch.nn.functional.pad(x, (0, pad))
    bits = x.reshape(*x.shape[:-1], nw, WORD_BITS).to(torch.int64)
    weights = torch.ones(WORD_BITS, dtype=torch.int64, device=x.device) << torch.arange(
        WORD_BITS, device=x.device
    )  # the last weight is -2**63: the sum is the two's-complement bit pattern
    return (bits * weights).sum(-1)


_LUT: dict[torch.device, torch.Tensor] = {}


def _byte_lut(device: torch.device) -> torch.Tensor:
    """``[256, 8]`` uint8: bit ``k`` of byte value ``v``."""
    if device not in _LUT:
        v = torch.arange(256, device=device)[:, None]
        _LUT[device] = ((v >> torch.arange(8, device=device)) & 1).to(torch.uint8)
    return _LUT[device]


def unpack(words: torch.Tensor, W: int) -> torch.Tensor:
    """Inverse of :func:`pack`: ``[..., nw]`` int64 -> ``[..., W]`` uint8 0/1."""
    nw = words.shape[-1]
    byts = words.contiguous().view(torch.uint8)  # little-endian: byte j = bits 8j..8j+7
    bits = _byte_lut(words.device)[byts.long()]  # [..., nw * 8, 8]
    return bits.reshape(*words.shape[:-1], nw * WORD_BITS)[..., :W]


def _right(x: torch.Tensor) -> torch.Tensor:
    """``out[c] = x[c + 1]`` along the packed columns."""
    out = (x >> 1) & _LOW63
    if x.shape[-1] > 1:
        out[..., :-1] |= (x[..., 1:] & 1) << (WORD_BITS - 1)
    return out


def _left(x: torch.Tensor) -> torch.Tensor:
    """``out[c] = x[c - 1]`` along the packed columns."""
    out = x << 1
    if x.shape[-1] > 1:
        out[..., 1:] |= (x[..., :-1] >> (WORD_BITS - 1)) & 1
    return out


def _down(x: torch.Tensor) -> torch.Tensor:
    """``out[r] = x[r - 1]`` (rows are dim -2)."""
    out = torch.zeros_like(x)
    out[..., 1:, :] = x[..., :-1, :]
    return out


def _up(x: torch.Tensor) -> torch.Tensor:
    """``out[r] = x[r + 1]``."""
    out = torch.zeros_like(x)
    out[..., :-1, :] = x[..., 1:, :]
    return out


def _sources(shape, sources: torch.Tensor, W: int) -> torch.Tensor:
    B, M, H, nw = shape
    frontier = torch.zeros(B, M, H, nw, dtype=torch.int64, device=sources.device)
    r, c = sources[..., 0], sources[..., 1]
    word = c // WORD_BITS
    bit = torch.ones_like(c) << (c % WORD_BITS)
    bi = torch.arange(B, device=sources.device)[:, None].expand(B, M)
    mi = torch.arange(M, device=sources.device)[None, :].expand(B, M)
    frontier[bi, mi, r, word] = bit
    return frontier


def _bfs(grid: torch.Tensor, sources: torch.Tensor, directions: bool, distances=None):
    # ``distances``: a list that receives the binary digits of the BFS layer as bit planes
    # (plane k holds bit k of every cell's distance), so distance maps cost a few ors per layer
    B, H, W = grid.shape
    M = sources.shape[1]
    free = pack(~grid)[:, None]  # [B, 1, H, nw]
    frontier = _sources((B, M, H, free.shape[-1]), sources, W) & free
    visited = frontier.clone()
    planes = [torch.zeros_like(frontier) for _ in range(4)] if directions else None
    layer = 0
    while True:
        layer += 1
        # shifted[k][cell] = frontier at the neighbour in direction k (up, down, left, right)
        shifted = (_down(frontier), _up(frontier), _left(frontier), _right(frontier))
        new = shifted[0] | shifted[1]
        new |= shifted[2]
        new |= shifted[3]
        new &= free
        new &= ~visited
        if layer % 4 == 0 and not bool(new.any()):
            break
        if directions:
            # a cell reached now lowers its distance by moving to a last-layer neighbour
            for plane, nb in zip(planes, shifted, strict=True):
                plane |= new & nb
        if distances is not None:
            while len(distances) < layer.bit_length():
                distances.append(torch.zeros_like(frontier))
            for k in range(layer.bit_length()):
                if (layer >> k) & 1:
                    distances[k] |= new
        visited |= new
        frontier = new
    return visited, planes


def direction_planes(grid: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
    """The four direction channels of every goal's BFS, ``[B, M, 4, H, W]`` bool.

    Channel ``k`` (up, down, left, right) is set on a free cell from which moving in
    direction ``k`` lowers the shortest-path distance to the goal by exactly one (the same as
    :func:`maif.envs.bfs.direction_maps` of :func:`maif.envs.bfs.distance_maps`).

    Args:
        grid: ``[B, H, W]`` bool obstacles.
        goals: ``[B, M, 2]`` int64 free cells.
    """
    W = grid.shape[-1]
    _, planes = _bfs(grid, goals, directions=True)
    return torch.stack([unpack(p, W).bool() for p in planes], dim=2)


def _compiled(grid: torch.Tensor) -> bool:
    """Whether the compiled CPU BFS serves a search on ``grid``'s device."""
    return HAVE_NUMBA and grid.device.type == "cpu"


def _check_cells(grid: torch.Tensor, cells: torch.Tensor, what: str) -> None:
    """The compiled kernels index without bounds checks: refuse cells off the map first."""
    B, H, W = grid.shape
    if cells.ndim != 3 or cells.shape[0] != B or cells.shape[-1] != 2:
        raise ValueError(f"{what} must be [B={B}, M, 2] cells, got {list(cells.shape)}")
    off = (cells[..., 0] < 0) | (cells[..., 0] >= H) | (cells[..., 1] < 0) | (cells[..., 1] >= W)
    if bool(off.any()):
        b, m = off.nonzero()[0].tolist()
        raise IndexError(
            f"{what}[{b}, {m}] = {tuple(cells[b, m].tolist())} is off the {H} x {W} map"
        )


def _compiled_bits_and_distance(
    grid: torch.Tensor, goals: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    _check_cells(grid, goals, "goals")
    B, H, W = grid.shape
    M = goals.shape[1]
    bits = torch.empty(B, M, H, W, dtype=torch.uint8)
    dist = torch.empty(B, M, H, W, dtype=torch.int32)
    bits_and_distance_kernel(
        grid.to(torch.bool).contiguous().numpy(),
        goals.to(torch.int64).contiguous().numpy(),
        bits.numpy(),
        dist.numpy(),
    )
    return bits, dist


def direction_bits(grid: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
    """:func:`direction_planes` packed into one ``uint8 [B, M, H, W]`` (bit ``k`` = plane ``k``)."""
    if _compiled(grid):
        return _compiled_bits_and_distance(grid, goals)[0]
    return _tensor_direction_bits(grid, goals)


def _tensor_direction_bits(grid: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
    W = grid.shape[-1]
    _, planes = _bfs(grid, goals, directions=True)
    out = unpack(planes[0], W)
    for k in (1, 2, 3):
        out |= unpack(planes[k], W) << k
    return out


def direction_bits_and_distance(
    grid: torch.Tensor, goals: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`direction_bits` and the distance maps of the same BFS.

    Returns:
        ``(bits uint8 [B, M, H, W], distance int32 [B, M, H, W])``; the distance is that of
        :func:`maif.envs.bfs.distance_maps` (``-1`` on obstacles and unreachable cells).

    Example:
        >>> grid = torch.zeros(1, 2, 3, dtype=torch.bool); grid[0, 0, 1] = True
        >>> direction_bits_and_distance(grid, torch.tensor([[[0, 2]]]))[1][0, 0].tolist()
        [[4, -1, 0], [3, 2, 1]]
    """
    if _compiled(grid):
        return _compiled_bits_and_distance(grid, goals)
    return _tensor_bits_and_distance(grid, goals)


def _tensor_bits_and_distance(
    grid: torch.Tensor, goals: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    W = grid.shape[-1]
    digits: list[torch.Tensor] = []
    visited, planes = _bfs(grid, goals, directions=True, distances=digits)
    bits = unpack(planes[0], W)
    for k in (1, 2, 3):
        bits |= unpack(planes[k], W) << k
    dist = torch.zeros(bits.shape, dtype=torch.int32, device=grid.device)
    for k, plane in enumerate(digits):
        dist |= unpack(plane, W).to(torch.int32) << k
    dist.masked_fill_(unpack(visited, W) == 0, -1)
    return bits, dist


def reachable(grid: torch.Tensor, sources: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """Whether ``targets[b, m]`` is reachable from ``sources[b, m]``: ``[B, M]`` bool."""
    if _compiled(grid):
        _check_cells(grid, sources, "sources")
        _check_cells(grid, targets, "targets")
        out = torch.empty(sources.shape[:2], dtype=torch.bool)
        reachable_kernel(
            grid.to(torch.bool).contiguous().numpy(),
            sources.to(torch.int64).contiguous().numpy(),
            targets.to(torch.int64).contiguous().numpy(),
            out.numpy(),
        )
        return out
    return _tensor_reachable(grid, sources, targets)


def _tensor_reachable(grid: torch.Tensor, sources: torch.Tensor, targets: torch.Tensor):
    visited, _ = _bfs(grid, sources, directions=False)
    r, c = targets[..., 0], targets[..., 1]
    B, M = r.shape
    bi = torch.arange(B, device=grid.device)[:, None].expand(B, M)
    mi = torch.arange(M, device=grid.device)[None, :].expand(B, M)
    word = visited[bi, mi, r, c // WORD_BITS]
    return ((word >> (c % WORD_BITS)) & 1).bool()
