"""Compiled CPU goal BFS (numba): the CPU side of :mod:`maif.envs.bitbfs`.

The bit-packed BFS advances every search of a batch one layer per handful of tensor ops, which
suits a GPU and large batches, but a CPU env loads only the few instances that just finished
(a collector's partial reset): there each of the ~60 layers of a 32x32 map pays the tensor ops'
per-call overhead, ~22 ms per search batch (measured in a training collector: 21 % of its
time). Here each ``(env, agent)`` search is a plain queue BFS over the cells, one after the
other. The kernels are serial on purpose: loading or validating instances runs them, and
numba's parallel kernels start its threading layer (GNU OpenMP where present), after which a
``fork()`` (``maif evaluate``'s worker processes, its per-instance time limit) aborts the child
("fork() called from a process already using GNU OpenMP"). A partial reset searches a few
instances, for which threads would not pay anyway. The results are exactly those of the
bit-packed BFS (a property test checks the two against each other and against
:func:`maif.envs.bfs.distance_maps`).

Without numba (an optional dependency in principle) :data:`HAVE_NUMBA` is ``False`` and
:mod:`maif.envs.bitbfs` keeps its tensor code.
"""

from __future__ import annotations

import numpy as np

try:
    from numba import njit

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised where numba is missing
    HAVE_NUMBA = False

__all__ = ["HAVE_NUMBA", "bits_and_distance_kernel", "reachable_kernel"]

# up, down, left, right: the order of the direction bits (DESIGN §1's actions 0-3)
_DR = np.array([-1, 1, 0, 0], dtype=np.int64)
_DC = np.array([0, 0, -1, 1], dtype=np.int64)


def _search(grid, b, r0, c0, dist, queue):  # pragma: no cover - compiled
    """BFS of map ``b`` from ``(r0, c0)`` into ``dist`` (``[H, W]``, filled with -1 first)."""
    H, W = grid.shape[1], grid.shape[2]
    for r in range(H):
        for c in range(W):
            dist[r, c] = -1
    if grid[b, r0, c0]:
        return
    dist[r0, c0] = 0
    queue[0] = r0 * W + c0
    head, tail = 0, 1
    while head < tail:
        cell = queue[head]
        head += 1
        r, c = cell // W, cell % W
        d = dist[r, c] + 1
        for k in range(4):
            nr, nc = r + _DR[k], c + _DC[k]
            if 0 <= nr < H and 0 <= nc < W and not grid[b, nr, nc] and dist[nr, nc] < 0:
                dist[nr, nc] = d
                queue[tail] = nr * W + nc
                tail += 1


def bits_and_distance_kernel(grid, goals, bits, dist):  # pragma: no cover - compiled
    """Every goal's distance map and direction bits.

    Args:
        grid: ``[B, H, W]`` bool obstacles.
        goals: ``[B, M, 2]`` int64 cells.
        bits: out ``[B, M, H, W]`` uint8: bit ``k`` (up, down, left, right) where moving in
            direction ``k`` lowers the distance to the goal by one.
        dist: out ``[B, M, H, W]`` int32, ``-1`` on obstacles and unreachable cells.
    """
    B, M, H, W = dist.shape
    queue = np.empty(H * W, dtype=np.int64)
    for b in range(B):
        for m in range(M):
            d = dist[b, m]
            _search(grid, b, goals[b, m, 0], goals[b, m, 1], d, queue)
            for r in range(H):
                for c in range(W):
                    v = 0
                    if d[r, c] > 0:
                        for k in range(4):
                            nr, nc = r + _DR[k], c + _DC[k]
                            if 0 <= nr < H and 0 <= nc < W and d[nr, nc] == d[r, c] - 1:
                                v |= 1 << k
                    bits[b, m, r, c] = v


def reachable_kernel(grid, sources, targets, out):  # pragma: no cover - compiled
    """``out[b, m]``: whether ``targets[b, m]`` is reachable from ``sources[b, m]``."""
    B, M = out.shape
    H, W = grid.shape[1], grid.shape[2]
    queue = np.empty(H * W, dtype=np.int64)
    dist = np.empty((H, W), dtype=np.int32)
    for b in range(B):
        for m in range(M):
            _search(grid, b, sources[b, m, 0], sources[b, m, 1], dist, queue)
            out[b, m] = dist[targets[b, m, 0], targets[b, m, 1]] >= 0


if HAVE_NUMBA:
    _search = njit(cache=True)(_search)
    bits_and_distance_kernel = njit(cache=True)(bits_and_distance_kernel)
    reachable_kernel = njit(cache=True)(reachable_kernel)
