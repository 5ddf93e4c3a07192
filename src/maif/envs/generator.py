"""Seeded MAiF instance generation (the paper protocol of DESIGN §1, and a training mode).

Paper protocol on an ``L x L`` map with formation size ``f``: ``floor((L^2 - 2 f^2) * density)``
obstacles uniformly at random outside the top-left and bottom-right ``f x f`` squares; ``M``
distinct starts uniform in the top-left square; ``goal = start + (L - f, L - f)`` (so the desired
formation is the start shape and ``F(0) = 0``); maps where some goal is unreachable from its
start are resampled. Dynamic instances add ``goals_switch``: ``M`` distinct cells of the
bottom-right square, and ``switch_step``.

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

import torch
from tensordict import TensorDict

from maif.envs.bitbfs import reachable

__all__ = ["InstanceGenerator", "instance_seed"]

logger = logging.getLogger(__name__)

IntRange = int | tuple[int, int]
FloatRange = float | tuple[float, float]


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


@dataclass
class InstanceGenerator:
    """Samples instance sets (``TensorDict [n]`` in the format of DESIGN §2).

    Args:
        map_size: ``L`` or an inclusive range of it.
        formation_size: ``f`` or an inclusive range (``2 f <= L`` is required so the two
            corner squares do not overlap).
        num_agents: ``M`` or an inclusive range (one draw per :meth:`sample` call).
        density: obstacle density of the cells outside the corner squares, or a range.
        dynamic: add ``goals_switch`` / ``switch_step`` (dynamic formation).
        switch_step: step of the formation switch for dynamic instances.
        seed: seed of the generator's own RNG (``None``: nondeterministic).
        max_resamples: rounds of map resampling before giving up on reachability.

    Example:
        >>> gen = InstanceGenerator(map_size=16, formation_size=4, num_agents=5, seed=0)
        >>> td = gen.sample(3)
        >>> td["grid"].shape, td["starts"].shape
        (torch.Size([3, 16, 16]), torch.Size([3, 5, 2]))
        >>> bool((td["goals"] - td["starts"] == 12).all())
        True
    """

    map_size: IntRange = 32
    formation_size: IntRange = 9
    num_agents: IntRange = 10
    density: FloatRange = 0.1
    dynamic: bool = False
    switch_step: int = 30
    seed: int | None = None
    max_resamples: int = 100
    rng: torch.Generator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._L = _bounds("map_size", self.map_size, int)
        self._f = _bounds("formation_size", self.formation_size, int)
        self._M = _bounds("num_agents", self.num_agents, int)
        self._d = _bounds("density", self.density, float)
        if self._f[0] < 1 or self._M[0] < 1:
            raise ValueError(
                f"formation_size and num_agents must be >= 1, got {self.formation_size}, "
                f"{self.num_agents}"
            )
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
        if not (0.0 <= self._d[0] and self._d[1] < 1.0):
            raise ValueError(f"density must lie in [0, 1), got {self.density}")
        if self.dynamic and self.switch_step < 1:
            raise ValueError(f"switch_step must be >= 1, got {self.switch_step}")
        self.rng = torch.Generator()
        self.manual_seed(self.seed)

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
        H = max(p["grid"].shape[-1] for p in parts)
        if any(p["grid"].shape[-1] != H for p in parts):  # map-size ranges: pad like sample
            for p in parts:
                pad = H - p["grid"].shape[-1]
                p["grid"] = torch.nn.functional.pad(p["grid"], (0, pad, 0, pad), value=True)
        return torch.cat(parts)

    def sample(self, n: int, num_agents: int | None = None) -> TensorDict:
        """Sample ``n`` instances (all with the same ``M``)."""
        if n < 1:
            raise ValueError(f"number of instances must be >= 1, got {n}")
        M = int(self._draw_int(*self._M, 1)) if num_agents is None else int(num_agents)
        L = self._draw_int(*self._L, n)
        f = self._draw_int(*self._f, n)
        if M > int((f**2).min()):
            raise ValueError(f"{M} agents do not fit in a {int(f.min())}^2 formation square")
        dens = (
            torch.rand(n, generator=self.rng, dtype=torch.float64) * (self._d[1] - self._d[0])
            + self._d[0]
        )
        H = int(L.max())
        r = torch.arange(H).view(1, H, 1)
        c = torch.arange(H).view(1, 1, H)
        Lv, fv = L.view(n, 1, 1), f.view(n, 1, 1)
        inside = (r < Lv) & (c < Lv)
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
