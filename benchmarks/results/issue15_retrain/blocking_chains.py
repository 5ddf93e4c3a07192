"""Issue 15, nineteenth session: what blocks the agents of a jam, and how far away is it?

For every agent off its goal in the jam sets of ``jam_sets.sh`` (the fifth model's team at the
onset of its final stall, and 16 steps before), follow the chain of blockers: the agent's first
shortest-path next cell (BFS distance to its goal, the action order of ``ACTION_DELTAS``); if
another agent stands there, that agent's own next cell, and so on, until a free cell (the chain
ends at an agent that could move), an agent on its goal (a seated agent that would have to step
aside), or an agent already in the chain (a cycle). The span of a chain is the largest
Chebyshev distance from the first agent to any agent of it: a span above 5 leaves the chain's end
outside the network's raster of the others (``model.rel_radius=5``; the field of view is 9x9,
radius 4).

Usage::

    python3 benchmarks/results/issue15_retrain/blocking_chains.py sets/jam/L32_M30 ...
"""

from __future__ import annotations

import sys
from collections import Counter

from maif.data import load_instances
from maif.envs import ACTION_DELTAS, distance_maps


def next_cell(dist, pos: list, i: int) -> tuple[int, int] | None:
    """Agent ``i``'s first shortest-path neighbour (``dist``: its ``[H, W]`` BFS map)."""
    H, W = dist.shape
    r, c = pos[i]
    d = int(dist[r, c])
    for dr, dc in ACTION_DELTAS[:4].tolist():
        rr, cc = r + dr, c + dc
        if 0 <= rr < H and 0 <= cc < W and int(dist[rr, cc]) == d - 1:
            return rr, cc
    return None


def chains(insts) -> tuple[Counter, Counter, int]:
    """(chain ends, spans of the blocked agents' chains, off-goal agents) over a set."""
    dist = distance_maps(insts["grid"], insts["goals"])  # [N, M, H, W]
    ends, spans, off = Counter(), Counter(), 0
    N, M = insts["starts"].shape[:2]
    for n in range(N):
        pos = insts["starts"][n].tolist()
        goal = insts["goals"][n].tolist()
        where = {tuple(p): i for i, p in enumerate(pos)}
        for i in range(M):
            if pos[i] == goal[i]:
                continue
            off += 1
            cell = next_cell(dist[n, i], pos, i)
            if cell is None or cell not in where:
                ends["not blocked"] += 1
                continue
            seen, j, span = {i}, where[cell], 0
            while True:
                span = max(span, abs(pos[j][0] - pos[i][0]), abs(pos[j][1] - pos[i][1]))
                if j in seen:
                    ends["cycle"] += 1
                    break
                seen.add(j)
                if pos[j] == goal[j]:
                    ends["seated agent"] += 1
                    break
                nxt = next_cell(dist[n, j], pos, j)
                if nxt is None or nxt not in where:
                    ends["an agent free to move"] += 1
                    break
                j = where[nxt]
            spans[span] += 1
    return ends, spans, off


def main() -> None:
    for path in sys.argv[1:]:
        ends, spans, off = chains(load_instances(path))
        blocked = sum(spans.values())
        far = sum(v for s, v in spans.items() if s > 5)
        print(f"{path}: {off} agents off their goals")
        for name in ("not blocked", "seated agent", "an agent free to move", "cycle"):
            print(f"  chain ends at {name}: {ends[name]} ({ends[name] / off:.1%})")
        print(
            f"  blocked agents' chain spans: {dict(sorted(spans.items()))}; span > 5 (outside "
            f"the raster): {far} of {blocked} ({far / max(blocked, 1):.1%})"
        )


if __name__ == "__main__":
    main()
