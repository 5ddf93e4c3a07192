"""Numba kernel of SPP's space-time A* (optional: used when ``numba`` is importable).

The profile of SPP on 64 x 64 maps with 30 agents is all interpreter time inside the A* loop
(about 250 k pops per instance), so this module compiles that loop. It is the same search as
:func:`maif.planners.astar.spacetime_astar` (same f-values, same tie-breaking by deeper node
then generation order), with dense arrays instead of sets: ``occ[(t) * HW + v]`` vertex
reservations, ``came[t * HW + v]`` the cell the reserving agent left at ``t - 1`` (swap test),
``goal_from[v]`` the step from which a finished agent holds ``v``. The tests check that both
implementations return the same paths.
"""

from __future__ import annotations

import heapq

import numpy as np

try:
    from numba import njit

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - numba is optional
    HAVE_NUMBA = False

__all__ = ["HAVE_NUMBA", "astar_kernel"]


def _astar_kernel(
    start,
    goal,
    h,
    nbr,
    nnbr,
    occ,
    came,
    goal_from,
    goal_ok_from,
    lam,
    mu,
    mode,
    rows,
    cum,
    xr,
    xc,
    max_t,
    m2k,
    best,
    parent,
    touched,
):  # pragma: no cover - compiled
    HW = h.shape[0]
    INF = 1e300
    n_touched = 0
    heap = [(lam * h[start], 0, 0, 0.0, start, 0)]
    best[start] = 0.0
    parent[start] = -1
    touched[n_touched] = start
    n_touched += 1
    ctr = 0
    T = rows.shape[0] - 1
    result_key = -1
    while len(heap) > 0:
        item = heapq.heappop(heap)
        g = item[3]
        v = item[4]
        t = item[5]
        key = t * HW + v
        if g > best[key]:
            continue
        if v == goal and t >= goal_ok_from:
            result_key = key
            break
        t1 = t + 1
        if t1 > max_t:
            continue
        base = t1 * HW
        r = t1 if t1 < T else T
        for k in range(nnbr[v]):
            u = nbr[v, k]
            nk = base + u
            if occ[nk]:
                continue
            if t1 >= goal_from[u]:
                continue
            if u != v and came[base + v] == u:
                continue
            hu = h[u]
            if hu < 0 or t1 + hu > max_t:
                continue
            ng = g + lam
            if mode == 1:
                x0 = xr[u]
                x1 = xc[u]
                s = 0.0
                if x0 < rows[r, 0]:
                    s += rows[r, 0] - x0
                elif x0 > rows[r, 1]:
                    s += x0 - rows[r, 1]
                if x1 < rows[r, 2]:
                    s += rows[r, 2] - x1
                elif x1 > rows[r, 3]:
                    s += x1 - rows[r, 3]
                ng += mu * s
            elif mode == 2:
                x0 = xr[u]
                x1 = xc[u]
                d0 = rows[r, 0] if x0 < rows[r, 0] else (rows[r, 1] if x0 > rows[r, 1] else x0)
                d1 = rows[r, 2] if x1 < rows[r, 2] else (rows[r, 3] if x1 > rows[r, 3] else x1)
                ng += mu * (
                    m2k * d0
                    - rows[r, 4]
                    + rows[r, 5]
                    + abs(x0 - d0)
                    + m2k * d1
                    - rows[r, 6]
                    + rows[r, 7]
                    + abs(x1 - d1)
                )
            if ng < best[nk]:
                if best[nk] >= INF:
                    touched[n_touched] = nk
                    n_touched += 1
                best[nk] = ng
                parent[nk] = key
                ctr += 1
                fu = ng + lam * hu
                if mode == 2:
                    fu += mu * (cum[t1 + hu + 1] - cum[t1 + 1])
                heapq.heappush(heap, (fu, -t1, ctr, ng, u, t1))
    # path
    length = 0
    k = result_key
    while k >= 0:
        length += 1
        k = parent[k]
    out = np.empty(length, dtype=np.int64)
    k = result_key
    i = length - 1
    while k >= 0:
        out[i] = k % HW
        i -= 1
        k = parent[k]
    for i in range(n_touched):
        best[touched[i]] = INF
    return out


astar_kernel = njit(cache=True)(_astar_kernel) if HAVE_NUMBA else None
