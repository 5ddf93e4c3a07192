"""Seeded MAiF instance generation (the paper protocol of DESIGN §1, scattered starts, and a
training mode).

Two layouts (``InstanceGenerator(layout=...)``):

* ``"paper"`` (DESIGN §1) on an ``L x L`` map with formation size ``f``:
  ``floor((L^2 - 2 f^2) * density)`` obstacles uniformly at random outside the top-left and
  bottom-right ``f x f`` squares; ``M`` distinct starts uniform in the top-left square;
  ``goal = start + (L - f, L - f)`` (so the desired formation is the start shape and
  ``F(0) = 0``); maps where some goal is unreachable from its start are resampled. Dynamic
  instances add ``goals_switch``: ``M`` distinct cells of the bottom-right square, and
  ``switch_step``.
* ``"scattered"``, like a MovingAI *random* scenario (Stern et al. 2019): ``floor(L^2 *
  density)`` obstacles uniformly anywhere on the map (no square is kept free, there is no
  ``f``); ``M`` distinct starts uniform over the free cells and, independently, ``M`` distinct
  goals uniform over the free cells, assigned to the agents in random order. The desired
  formation is the goal shape, so ``F(0)`` is generally ``> 0``. As in MovingAI's random
  scenarios there is no minimum start-goal distance (their bucket 0 holds pairs one cell
  apart), and a goal may be its agent's own start or another agent's start. An instance where
  some goal (or switch goal) is unreachable from its agent's start is redrawn whole (map, starts
  and goals), so instances are uniform among the valid ones. Dynamic instances draw
  ``goals_switch`` as ``M`` more distinct free cells, each reachable from its agent's start.

Training mode: any of ``map_size``, ``formation_size`` and ``density`` may be an inclusive
range ``(lo, hi)``, drawn per instance; ``num_agents`` may be a range too, drawn once per
:meth:`InstanceGenerator.sample` call (all instances of one call share ``M``). Instances with
different map sizes are padded on the bottom and right with obstacles to the largest size, which
changes nothing: outside the map counts as obstacle everywhere in maif.

Generation runs on the CPU with a ``torch.Generator``: the same seed gives the same instances on
any machine. :meth:`InstanceGenerator.sample` draws a batch from the generator's running RNG
(training); :meth:`InstanceGenerator.sample_set` (``maif generate``) draws instance ``i`` from
its own RNG seeded by ``(seed, i)`` alone, so a set of 10 is the prefix of a set of 100 with
the same seed and setting.
"""

from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass, field
from typing import Literal

import torch
from tensordict import TensorDict, TensorDictBase

from maif.envs.bitbfs import reachable

__all__ = ["LAYOUTS", "InstanceGenerator", "instance_seed", "pad_grids"]

logger = logging.getLogger(__name__)

IntRange = int | tuple[int, int]
FloatRange = float | tuple[float, float]
Layout = Literal["paper", "scattered"]
#: The instance layouts of :class:`InstanceGenerator` (see the module docstring).
LAYOUTS: tuple[str, ...] = ("paper", "scattered")
_DEFAULT_FORMATION_SIZE = 9


def _bounds(name: str, value, cast) -> tuple:
    lo, hi = (value, value) if not isinstance(value, (tuple, list)) else tuple(value)
    lo, hi = cast(lo), cast(hi)
    if lo > hi:
        raise ValueError(f"{name} range ({lo}, {hi}) is empty")
    return lo, hi


def instance_seed(seed: int, index: int) -> int:
    """The RNG seed of instance ``index`` of the set with ``seed`` (a 63-bit hash of both).

    Example:
        >>> instance_seed(0, 1) != instance_seed(1, 0)
        True
    """
    digest = hashlib.blake2b(f"maif:{int(seed)}:{int(index)}".encode(), digest_size=8).digest()
    return int.from_bytes(digest, "little") >> 1


def pad_grids(instances: TensorDictBase, size: int | tuple[int, int]) -> TensorDictBase:
    """The instances with their grids padded to ``size`` by obstacles at the bottom and right.

    Padding changes nothing: outside the map counts as obstacle everywhere in maif. Returns a
    new tensordict (the same tensors but the grid); ``instances`` is not modified, and is
    returned as is when its grids already have that size.

    Args:
        instances: an instance set (``grid [N, h, w]``).
        size: ``H`` or ``(H, W)``, at least ``(h, w)``.

    Example:
        >>> gen = InstanceGenerator(map_size=8, formation_size=3, num_agents=2, seed=0)
        >>> td = pad_grids(gen.sample(2), 10)
        >>> td["grid"].shape, bool(td["grid"][:, 8:].all() and td["grid"][:, :, 8:].all())
        (torch.Size([2, 10, 10]), True)
    """
    H, W = (size, size) if isinstance(size, int) else (int(size[0]), int(size[1]))
    grid = instances["grid"]
    h, w = grid.shape[-2:]
    if (h, w) == (H, W):
        return instances
    if h > H or w > W:
        raise ValueError(f"cannot pad {h}x{w} grids to the smaller size {H}x{W}")
    padded = torch.ones(*grid.shape[:-2], H, W, dtype=torch.bool, device=grid.device)
    padded[..., :h, :w] = grid
    out = instances.copy()  # shallow: the other entries are shared, the caller's td unchanged
    out.set("grid", padded)
    return out


def _canvas(L: torch.Tensor):
    """``(H, rows [1, H, 1], cols [1, 1, H], inside [n, H, H])`` for map sizes ``L [n]``
    padded to ``H = max(L)``."""
    H = int(L.max())
    r = torch.arange(H).view(1, H, 1)
    c = torch.arange(H).view(1, 1, H)
    Lv = L.view(-1, 1, 1)
    return H, r, c, (r < Lv) & (c < Lv)


@dataclass
class InstanceGenerator:
    """Samples instance sets (``TensorDict [n]`` in the format of DESIGN §2).

    Args:
        map_size: ``L`` or an inclusive range of it.
        formation_size: ``f`` or an inclusive range (``2 f <= L`` is required so the two
            corner squares do not overlap); ``None`` means 9 in the paper layout. The scattered
            layout has no corner squares: ``formation_size`` must be ``None`` there.
        num_agents: ``M`` or an inclusive range (one draw per :meth:`sample` call).
        density: obstacle density, or a range: of the cells outside the corner squares in the
            paper layout, of the whole map in the scattered layout.
        dynamic: add ``goals_switch`` / ``switch_step`` (dynamic formation).
        switch_step: step of the formation switch for dynamic instances.
        seed: seed of the generator's own RNG (``None``: nondeterministic).
        max_resamples: rounds of resampling before giving up on reachability.
        layout: ``"paper"`` (DESIGN §1: starts in the top-left ``f x f`` square, goals the same
            shape in the bottom-right one, ``F(0) = 0``) or ``"scattered"`` (starts and goals
            uniform over the free cells of the whole map, MovingAI-style; the module docstring
            has the details).

    Example:
        >>> gen = InstanceGenerator(map_size=16, formation_size=4, num_agents=5, seed=0)
        >>> td = gen.sample(3)
        >>> td["grid"].shape, td["starts"].shape
        (torch.Size([3, 16, 16]), torch.Size([3, 5, 2]))
        >>> bool((td["goals"] - td["starts"] == 12).all())
        True
        >>> gen = InstanceGenerator(map_size=16, num_agents=5, seed=0, layout="scattered")
        >>> td = gen.sample(3)
        >>> int(td["grid"][0].sum())  # floor(16 * 16 * 0.1) obstacles anywhere
        25
        >>> bool(td["grid"][0][tuple(td["starts"][0].T)].any())  # starts on free cells
        False
    """

    map_size: IntRange = 32
    formation_size: IntRange | None = None
    num_agents: IntRange = 10
    density: FloatRange = 0.1
    dynamic: bool = False
    switch_step: int = 30
    seed: int | None = None
    max_resamples: int = 100
    layout: Layout = "paper"
    rng: torch.Generator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.layout not in LAYOUTS:
            raise ValueError(f"layout must be one of {', '.join(LAYOUTS)}, got {self.layout!r}")
        self._L = _bounds("map_size", self.map_size, int)
        self._M = _bounds("num_agents", self.num_agents, int)
        self._d = _bounds("density", self.density, float)
        if self._M[0] < 1:
            raise ValueError(f"num_agents must be >= 1, got {self.num_agents}")
        if self._L[0] < 1:
            raise ValueError(f"map_size must be >= 1, got {self.map_size}")
        if not (0.0 <= self._d[0] and self._d[1] < 1.0):
            raise ValueError(f"density must lie in [0, 1), got {self.density}")
        if self.layout == "paper":
            f = _DEFAULT_FORMATION_SIZE if self.formation_size is None else self.formation_size
            self._f = _bounds("formation_size", f, int)
            self._check_paper()
        else:
            if self.formation_size is not None:
                raise ValueError(
                    f"formation_size={self.formation_size} is a parameter of the paper layout "
                    "(its f x f corner squares); layout='scattered' draws starts and goals over "
                    "the whole map and the goal shape is the formation: pass "
                    "formation_size=None"
                )
            self._f = None
            L, d = self._L[0], self._d[1]
            free = L * L - int(L * L * d)
            if self._M[1] > free:
                raise ValueError(
                    f"{self._M[1]} agents need {self._M[1]} distinct free cells, but a "
                    f"{L}x{L} map at density {d:g} has only {free}"
                )
        if self.dynamic and self.switch_step < 1:
            raise ValueError(f"switch_step must be >= 1, got {self.switch_step}")
        self.rng = torch.Generator()
        self.manual_seed(self.seed)

    def _check_paper(self) -> None:
        if self._f[0] < 1:
            raise ValueError(f"formation_size must be >= 1, got {self.formation_size}")
        if 2 * self._f[1] > self._L[0]:
            raise ValueError(
                f"formation_size {self._f[1]} does not fit twice into map_size {self._L[0]}: "
                f"the top-left and bottom-right {self._f[1]}x{self._f[1]} squares would overlap"
            )
        if self._M[1] > self._f[0] ** 2:
            raise ValueError(
                f"{self._M[1]} agents do not fit in the {self._f[0] ** 2} free corner cells of a "
                f"{self._f[0]}x{self._f[0]} formation square"
            )

    def manual_seed(self, seed: int | None) -> None:
        """Reseed the generator's RNG (``None`` draws a fresh seed)."""
        if seed is None:
            self.rng.seed()
        else:
            self.rng.manual_seed(int(seed))

    @property
    def max_agents(self) -> int:
        return self._M[1]

    @property
    def max_map_size(self) -> int:
        return self._L[1]

    def _draw_int(self, lo: int, hi: int, n: int) -> torch.Tensor:
        return torch.randint(lo, hi + 1, (n,), generator=self.rng)

    def _pick(self, allowed: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
        """Uniformly choose ``k[i]`` cells among ``allowed[i]`` (``[n, C]`` bool) -> mask."""
        u = torch.rand(allowed.shape, generator=self.rng)
        u = u.masked_fill(~allowed, 2.0)
        rank = u.argsort(dim=1).argsort(dim=1)
        return allowed & (rank < k[:, None])

    def _obstacles(self, free_zone: torch.Tensor, inside: torch.Tensor, count: torch.Tensor):
        n = free_zone.shape[0]
        flat = self._pick((~free_zone & inside).view(n, -1), count)
        return flat.view_as(inside) | ~inside

    def sample_set(self, n: int, start: int = 0) -> TensorDict:
        """Instances ``start .. start + n - 1`` of the set of this seed and setting.

        Instance ``i`` is drawn from its own RNG seeded by ``(seed, i)`` only, so it does not
        depend on ``n`` (a set of 10 is the prefix of a set of 100) and one instance can be
        regenerated alone. Needs a fixed ``num_agents`` and an integer ``seed``; ranges of the
        other parameters are drawn per instance as in :meth:`sample`. The generator's running
        RNG (used by :meth:`sample`) is left untouched.

        Example:
            >>> gen = InstanceGenerator(map_size=12, formation_size=3, num_agents=3, seed=7)
            >>> a, b = gen.sample_set(5), gen.sample_set(2)
            >>> bool((a[:2] == b).all()), bool((a[3:] == gen.sample_set(2, start=3)).all())
            (True, True)
        """
        if n < 1:
            raise ValueError(f"number of instances must be >= 1, got {n}")
        if start < 0:
            raise ValueError(f"start must be >= 0, got {start}")
        if self.seed is None:
            raise ValueError("sample_set needs an integer seed: instance i is seeded by (seed, i)")
        if self._M[0] != self._M[1]:
            raise ValueError(
                f"sample_set needs a fixed num_agents (all instances of a set share M), "
                f"got the range {self.num_agents}"
            )
        saved = self.rng.get_state()
        parts = []
        try:
            for i in range(start, start + n):
                self.rng.manual_seed(instance_seed(int(self.seed), i))
                parts.append(self.sample(1))
        finally:
            self.rng.set_state(saved)
        H = max(p["grid"].shape[-1] for p in parts)  # map-size ranges: pad like sample
        return torch.cat([pad_grids(p, H) for p in parts])

    def sample(self, n: int, num_agents: int | None = None) -> TensorDict:
        """Sample ``n`` instances (all with the same ``M``)."""
        if n < 1:
            raise ValueError(f"number of instances must be >= 1, got {n}")
        M = int(self._draw_int(*self._M, 1)) if num_agents is None else int(num_agents)
        if self.layout == "scattered":
            return self._sample_scattered(n, M)
        L = self._draw_int(*self._L, n)
        f = self._draw_int(*self._f, n)
        if M > int((f**2).min()):
            raise ValueError(f"{M} agents do not fit in a {int(f.min())}^2 formation square")
        dens = self._draw_density(n)
        H, r, c, inside = _canvas(L)
        Lv, fv = L.view(n, 1, 1), f.view(n, 1, 1)
        top_left = (r < fv) & (c < fv)
        bottom_right = (r >= Lv - fv) & (c >= Lv - fv) & inside
        count = torch.floor((L**2 - 2 * f**2).double() * dens).long()

        starts_mask = self._pick(top_left.view(n, -1), torch.full((n,), M))
        starts_flat = starts_mask.nonzero()[:, 1].view(n, M)
        # shuffle agent order so agent index is not row-major position
        perm = torch.rand(n, M, generator=self.rng).argsort(dim=1)
        starts_flat = starts_flat.gather(1, perm)
        starts = torch.stack([starts_flat // H, starts_flat % H], dim=-1)
        goals = starts + (L - f).view(n, 1, 1)

        grid = self._obstacles(top_left | bottom_right, inside, count)
        todo = torch.arange(n)
        for _ in range(self.max_resamples):
            # the corner squares are obstacle-free (4-connected), so one start reaching one
            # goal means every start reaches every goal
            ok = reachable(grid[todo], goals[todo, :1], starts[todo, :1])[:, 0]
            todo = todo[~ok]
            if len(todo) == 0:
                break
            logger.debug("resampling %d maps with an unreachable goal", len(todo))
            grid[todo] = self._obstacles((top_left | bottom_right)[todo], inside[todo], count[todo])
        else:
            raise ValueError(
                f"could not place obstacles with every goal reachable after {self.max_resamples} "
                f"resamples (density {self.density} too high?)"
            )
        data = {"grid": grid, "starts": starts, "goals": goals}
        if self.dynamic:
            sw = self._pick(bottom_right.view(n, -1), torch.full((n,), M))
            sw_flat = sw.nonzero()[:, 1].view(n, M)
            sw_flat = sw_flat.gather(1, torch.rand(n, M, generator=self.rng).argsort(dim=1))
            data["goals_switch"] = torch.stack([sw_flat // H, sw_flat % H], dim=-1)
            data["switch_step"] = torch.full((n,), self.switch_step, dtype=torch.int64)
        return TensorDict(data, batch_size=[n])

    def _draw_density(self, n: int) -> torch.Tensor:
        """``n`` obstacle densities uniform in the ``density`` range (float64)."""
        u = torch.rand(n, generator=self.rng, dtype=torch.float64)
        return u * (self._d[1] - self._d[0]) + self._d[0]

    def _cells(self, free: torch.Tensor, M: int) -> torch.Tensor:
        """``M`` distinct cells uniform among ``free`` (``[n, H, W]``), in random agent order."""
        n, H, W = free.shape
        flat = self._pick(free.reshape(n, -1), torch.full((n,), M)).nonzero()[:, 1].view(n, M)
        flat = flat.gather(1, torch.rand(n, M, generator=self.rng).argsort(dim=1))
        return torch.stack([flat // W, flat % W], dim=-1)

    def _draw_scattered(self, inside: torch.Tensor, count: torch.Tensor, M: int) -> list:
        grid = self._obstacles(torch.zeros_like(inside), inside, count)
        roles = 3 if self.dynamic else 2  # starts, goals[, goals_switch]
        return [grid, *(self._cells(~grid, M) for _ in range(roles))]

    def _sample_scattered(self, n: int, M: int) -> TensorDict:
        L = self._draw_int(*self._L, n)
        dens = self._draw_density(n)
        H, r, c, inside = _canvas(L)
        count = torch.floor((L**2).double() * dens).long()
        parts = self._draw_scattered(inside, count, M)
        todo = torch.arange(n)
        for attempt in range(self.max_resamples + 1):
            grid, starts, *targets = (p[todo] for p in parts)
            ok = torch.ones(len(todo), dtype=torch.bool)
            for goals in targets:
                ok &= reachable(grid, starts, goals).all(dim=1)
            todo = todo[~ok]
            if len(todo) == 0:
                break
            if attempt == self.max_resamples:
                raise ValueError(
                    f"could not draw starts and goals with every goal reachable after "
                    f"{self.max_resamples} redraws (density {self.density} too high?)"
                )
            logger.debug("redrawing %d scattered instances with an unreachable goal", len(todo))
            redrawn = self._draw_scattered(inside[todo], count[todo], M)
            for part, new in zip(parts, redrawn, strict=True):
                part[todo] = new
        data = {"grid": parts[0], "starts": parts[1], "goals": parts[2]}
        if self.dynamic:
            data["goals_switch"] = parts[3]
            data["switch_step"] = torch.full((n,), self.switch_step, dtype=torch.int64)
        return TensorDict(data, batch_size=[n])
