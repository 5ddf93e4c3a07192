"""Shared pieces of the centralized planners: one instance, one plan, grids, deadlines.

Planners work on a single :class:`Instance` in plain Python/numpy. Cells are flat integers
``v = row * W + col``; :class:`GridGraph` holds the neighbour lists (wait included) and BFS
distance maps. :func:`plan_with_switch` turns any static planner into one for dynamic
formations (plan for the first goals, replan from the positions at ``switch_step``).

Example:
    >>> from maif.envs.grid import parse_map
    >>> from maif.planners.common import Instance
    >>> inst = Instance.from_map('''
    ...     a.A
    ...     ...
    ... ''')
    >>> inst.num_agents, inst.graph.dist(inst.goal_cells[0])[inst.graph.cell(0, 0)]
    (1, 2)
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

__all__ = [
    "GridGraph",
    "Instance",
    "Plan",
    "PlannerTimeoutError",
    "Deadline",
    "plan_with_switch",
    "paths_from_cells",
    "spacetime_path",
]

log = logging.getLogger(__name__)


class PlannerTimeoutError(RuntimeError):
    """Raised inside a planner when its time limit is spent."""


class Deadline:
    """A wall-clock budget checked cheaply inside search loops.

    Args:
        time_limit_s: seconds from now; ``None`` or ``inf`` for no limit.

    Example:
        >>> d = Deadline(None)
        >>> d.check(); d.tick(); d.expired()
        False
    """

    #: :meth:`tick` reads the clock once per this many calls (a power of two).
    TICKS_PER_CHECK = 1024

    def __init__(self, time_limit_s: float | None) -> None:
        self.limit = float("inf") if time_limit_s is None else float(time_limit_s)
        self.start = time.perf_counter()
        self.end = self.start + self.limit
        self._ticks = 0

    def tick(self) -> None:
        """Count one search step; :meth:`check` every ``TICKS_PER_CHECK`` steps."""
        self._ticks += 1
        if self._ticks & (self.TICKS_PER_CHECK - 1) == 0:
            self.check()

    def expired(self) -> bool:
        return time.perf_counter() > self.end

    def remaining(self) -> float:
        return self.end - time.perf_counter()

    def check(self) -> None:
        """Raise :class:`PlannerTimeoutError` when the budget is spent."""
        if time.perf_counter() > self.end:
            raise PlannerTimeoutError(f"time limit of {self.limit:g} s reached")


class GridGraph:
    """4-neighbour grid graph over flat cells with cached BFS distance maps.

    Args:
        grid: ``[H, W]`` bool array, ``True`` = obstacle.

    Example:
        >>> import numpy as np
        >>> g = GridGraph(np.array([[False, True], [False, False]]))
        >>> sorted(g.nbrs[g.cell(0, 0)])  # wait + down
        [0, 2]
    """

    def __init__(self, grid: np.ndarray) -> None:
        self.grid = np.asarray(grid, dtype=bool)
        self.H, self.W = self.grid.shape
        self.free = [not b for b in self.grid.reshape(-1).tolist()]
        H, W = self.H, self.W
        nbrs: list[tuple[int, ...]] = []
        moves: list[tuple[int, ...]] = []
        for v in range(H * W):
            if not self.free[v]:
                nbrs.append(())
                moves.append(())
                continue
            r, c = divmod(v, W)
            out = []
            for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
                rr, cc = r + dr, c + dc
                if 0 <= rr < H and 0 <= cc < W and self.free[rr * W + cc]:
                    out.append(rr * W + cc)
            moves.append(tuple(out))
            nbrs.append((v, *out))
        #: ``nbrs[v]``: the wait ``v`` then the free 4-neighbours.
        self.nbrs = nbrs
        #: ``moves[v]``: the free 4-neighbours only.
        self.moves = moves
        self._dist: dict[int, list[int]] = {}

    def nbr_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """``nbrs`` as a padded ``[HW, 5]`` int64 array and the counts ``[HW]`` (cached)."""
        if getattr(self, "_nbr_arrays", None) is None:
            n = self.H * self.W
            nbr = np.zeros((n, 5), dtype=np.int64)
            cnt = np.zeros(n, dtype=np.int64)
            for v, out in enumerate(self.nbrs):
                nbr[v, : len(out)] = out
                cnt[v] = len(out)
            self._nbr_arrays = (nbr, cnt)
        return self._nbr_arrays

    def dist_array(self, goal: int) -> np.ndarray:
        """:meth:`dist` as an int64 array (cached)."""
        cache = self.__dict__.setdefault("_dist_arr", {})
        a = cache.get(goal)
        if a is None:
            a = cache[goal] = np.asarray(self.dist(goal), dtype=np.int64)
        return a

    def cell(self, r: int, c: int) -> int:
        return int(r) * self.W + int(c)

    def rc(self, v: int) -> tuple[int, int]:
        return divmod(v, self.W)

    def on_map_free(self, r: int, c: int) -> bool:
        return 0 <= r < self.H and 0 <= c < self.W and self.free[r * self.W + c]

    def dist(self, goal: int) -> list[int]:
        """BFS distance from every cell to ``goal`` (``-1`` unreachable), cached."""
        d = self._dist.get(goal)
        if d is None:
            self.prefetch([goal])
            d = self._dist[goal]
        return d

    def prefetch(self, goals: list[int]) -> None:
        """Compute (and cache) the distance maps of several goals."""
        for g in goals:
            if g not in self._dist:
                self._dist[g] = self._bfs(g)

    def _bfs(self, goal: int) -> list[int]:
        dist = [-1] * (self.H * self.W)
        if not self.free[goal]:
            return dist
        moves = self.moves
        dist[goal] = 0
        frontier = [goal]
        d = 0
        while frontier:
            d += 1
            nxt = []
            for v in frontier:
                for u in moves[v]:
                    if dist[u] < 0:
                        dist[u] = d
                        nxt.append(u)
            frontier = nxt
        return dist


@dataclass
class Instance:
    """One MAiF instance in the planners' representation (numpy, flat cells).

    Attributes:
        grid: ``[H, W]`` bool.
        starts: ``[M, 2]`` int64 ``(row, col)``.
        goals: ``[M, 2]`` int64; also the desired formation.
        goals_switch: optional ``[M, 2]`` goals from ``switch_step`` on.
        switch_step: the step of the formation switch (with ``goals_switch``).

    Example:
        >>> import numpy as np
        >>> inst = Instance(np.zeros((2, 3), dtype=bool), [[0, 0]], [[1, 2]])
        >>> inst.start_cells, inst.goal_cells, inst.dynamic
        ([0], [5], False)
    """

    grid: np.ndarray
    starts: np.ndarray
    goals: np.ndarray
    goals_switch: np.ndarray | None = None
    switch_step: int | None = None
    _graph: GridGraph | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        self.grid = np.asarray(self.grid, dtype=bool)
        self.starts = np.asarray(self.starts, dtype=np.int64).reshape(-1, 2)
        self.goals = np.asarray(self.goals, dtype=np.int64).reshape(-1, 2)
        if self.goals_switch is not None:
            self.goals_switch = np.asarray(self.goals_switch, dtype=np.int64).reshape(-1, 2)
            self.switch_step = 30 if self.switch_step is None else int(self.switch_step)

    @property
    def num_agents(self) -> int:
        return int(self.starts.shape[0])

    @property
    def dynamic(self) -> bool:
        return self.goals_switch is not None

    @property
    def graph(self) -> GridGraph:
        if self._graph is None:
            self._graph = GridGraph(self.grid)
        return self._graph

    @cached_property
    def start_cells(self) -> list[int]:
        return [self.graph.cell(r, c) for r, c in self.starts.tolist()]

    @cached_property
    def goal_cells(self) -> list[int]:
        return [self.graph.cell(r, c) for r, c in self.goals.tolist()]

    def static(self, starts: np.ndarray | None = None, goals: np.ndarray | None = None) -> Instance:
        """A static instance on the same map (sharing the graph and its distance cache)."""
        return Instance(
            self.grid,
            self.starts if starts is None else starts,
            self.goals if goals is None else goals,
            _graph=self.graph,
        )

    @classmethod
    def from_tensordict(cls, td, index: int | None = None) -> Instance:
        """Read instance ``index`` of an instance set (or an unbatched instance)."""
        item = td if index is None else td[index]
        gs = item.get("goals_switch", None)
        ss = item.get("switch_step", None)
        return cls(
            item["grid"].cpu().numpy(),
            item["starts"].cpu().numpy(),
            item["goals"].cpu().numpy(),
            None if gs is None else gs.cpu().numpy(),
            None if ss is None else int(ss),
        )

    @classmethod
    def from_map(cls, text: str, **kwargs) -> Instance:
        """Build from a POGEMA-style string map (see :func:`maif.envs.grid.parse_map`)."""
        from maif.envs.grid import parse_map

        d = parse_map(text)
        return cls(d["grid"].numpy(), d["starts"].numpy(), d["goals"].numpy(), **kwargs)


@dataclass
class Plan:
    """A planner's answer: joint paths on success, a reason on failure.

    Attributes:
        paths: ``[M, T+1, 2]`` int64 positions at ``t = 0..T`` or ``None`` on failure.
        status: ``"solved"``, ``"failed"`` or ``"timeout"``.
        runtime_s: planning wall time.
        stats: planner-specific numbers (nodes expanded, CBS calls, ...).
        message: why it failed (empty on success).

    Example:
        >>> Plan(None, "timeout").success
        False
    """

    paths: np.ndarray | None
    status: str = "solved"
    runtime_s: float = 0.0
    stats: dict = field(default_factory=dict)
    message: str = ""

    @property
    def success(self) -> bool:
        return self.status == "solved" and self.paths is not None


def paths_from_cells(cell_paths: list[list[int]], W: int, length: int | None = None) -> np.ndarray:
    """Flat-cell paths (ragged) -> ``[M, T+1, 2]`` padded by repeating each last cell."""
    T1 = max(len(p) for p in cell_paths) if length is None else length
    out = np.empty((len(cell_paths), T1, 2), dtype=np.int64)
    for i, p in enumerate(cell_paths):
        q = list(p) + [p[-1]] * (T1 - len(p))
        a = np.asarray(q[:T1], dtype=np.int64)
        out[i, :, 0] = a // W
        out[i, :, 1] = a % W
    return out


def trim_paths(paths: np.ndarray) -> np.ndarray:
    """Drop trailing steps at which nobody moves."""
    T1 = paths.shape[1]
    while T1 > 1 and (paths[:, T1 - 1] == paths[:, T1 - 2]).all():
        T1 -= 1
    return paths[:, :T1]


def plan_with_switch(
    plan_static: Callable[[Instance, Deadline], np.ndarray | None],
    instance: Instance,
    deadline: Deadline,
) -> np.ndarray | None:
    """Run a static planner, handling the dynamic formation rule of DESIGN §1.

    ``plan_static(instance, deadline)`` returns ``[M, T+1, 2]`` paths ending on the goals, or
    ``None``. For a dynamic instance the paths for the first goals are cut (or padded by
    waiting at the goals) at ``switch_step``, and a second plan from those positions to
    ``goals_switch`` is appended, so the makespan is never before the switch.
    """
    first = plan_static(instance.static(), deadline)
    if first is None or not instance.dynamic:
        return first
    s = int(instance.switch_step)
    if first.shape[1] < s + 1:
        pad = np.repeat(first[:, -1:], s + 1 - first.shape[1], axis=1)
        first = np.concatenate([first, pad], axis=1)
    first = first[:, : s + 1]
    log.debug("replanning at the switch step %d", s)
    second = plan_static(
        instance.static(starts=first[:, -1], goals=instance.goals_switch), deadline
    )
    if second is None:
        return None
    return np.concatenate([first, second[:, 1:]], axis=1)


def run_planner(
    plan_static: Callable[[Instance, Deadline], np.ndarray | None],
    instance: Instance,
    time_limit_s: float | None,
    stats: dict | None = None,
) -> Plan:
    """Time a planner with a deadline and wrap its answer (or failure) in a :class:`Plan`."""
    deadline = Deadline(time_limit_s)
    stats = {} if stats is None else stats
    try:
        paths = plan_with_switch(plan_static, instance, deadline)
    except PlannerTimeoutError as err:
        return Plan(None, "timeout", time.perf_counter() - deadline.start, stats, str(err))
    runtime = time.perf_counter() - deadline.start
    if paths is None:
        return Plan(None, "failed", runtime, stats, "no plan found")
    return Plan(paths, "solved", runtime, stats)


def spacetime_path(key: int, parent: dict[int, int], HW: int) -> list[int]:
    """Cells of a space-time search path ending at node ``key = t * HW + cell``, following
    ``parent`` back to the root (whose parent is ``-1``)."""
    out = []
    while key >= 0:
        out.append(key % HW)
        key = parent[key]
    return out[::-1]
