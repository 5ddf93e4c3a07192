"""A distribution of instance generators: every batch mixes their instances (issue 15).

:class:`InstanceMixture` draws, per instance, one of its components (``InstanceGenerator`` s of
one agent count) with the given weights, lets each component sample its share, and returns one
instance set in the drawn order. Grids of smaller maps are padded to the largest map with
obstacles at the bottom and right (:func:`maif.envs.generator.pad_grids`, as ``MAiFEnv`` pads
generator grids). When some but not all components are dynamic, every instance carries
``goals_switch`` / ``switch_step``: a static instance gets ``goals_switch = goals`` and
``switch_step = 0``, which ``MAiFEnv`` reads as "no switch" (step 0 is never reached after a
step and never pending), so it plays exactly as it would alone.

It offers what ``MAiFEnv``'s sampled mode uses of a generator (``num_agents``,
``max_map_size``, ``dynamic``, :meth:`~InstanceMixture.sample`,
:meth:`~InstanceMixture.manual_seed`), so ``MAiFEnv(generator=InstanceMixture(...))`` trains on
the mixture. The trainer builds one from a curriculum level with several map sizes, layouts or a
share of dynamic formations (:class:`maif.trainers.config.LevelConfig`).

Example:
    >>> from maif.envs import InstanceGenerator, InstanceMixture, MAiFEnv
    >>> mix = InstanceMixture(
    ...     [InstanceGenerator(12, 3, 3), InstanceGenerator(16, 3, 3, dynamic=True)],
    ...     weights=[3, 1],
    ...     seed=0,
    ... )
    >>> td = mix.sample(8)
    >>> td["grid"].shape, td["switch_step"].tolist()  # 0: a static instance of the 12x12 maps
    (torch.Size([8, 16, 16]), [30, 0, 0, 30, 0, 30, 0, 0])
    >>> MAiFEnv(generator=mix, batch_size=[2]).rollout(3)["agents", "observation"].shape
    torch.Size([2, 3, 3, 6, 9, 9])
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase

from maif.envs.generator import InstanceGenerator, pad_grids
from maif.envs.pool import InstancePool

__all__ = ["InstanceMixture", "component_seed"]


def component_seed(seed: int, index: int) -> int:
    """The seed of component ``index`` of a mixture seeded with ``seed`` (a 63-bit hash).

    Example:
        >>> component_seed(0, 1) != component_seed(0, 0)
        True
    """
    digest = hashlib.blake2b(
        f"maif:mixture:{int(seed)}:{int(index)}".encode(), digest_size=8
    ).digest()
    return int.from_bytes(digest, "little") >> 1


class InstanceMixture:
    """Samples instance sets whose instances come from several generators.

    Args:
        generators: the components: :class:`~maif.envs.InstanceGenerator` s (or mixtures, or
            :class:`~maif.envs.InstancePool` s of stored instances) with
            the same ``num_agents`` (one int, or one ``(lo, hi)`` range drawn once per
            :meth:`sample` call, as ``InstanceGenerator`` does).
        weights: one non-negative weight per component (normalised; a zero weight never draws
            its component); ``None`` draws every component equally often.
        seed: ``None`` leaves the components' RNGs as they are and seeds the mixture's own
            choice RNG nondeterministically; an int is :meth:`manual_seed` (the choice RNG and
            every component reseeded from it), so one seed fixes the whole stream.

    Raises:
        ValueError: no component, a component that is not a generator, different agent counts,
            or bad weights (wrong length, negative, not finite, zero sum), naming the component
            or the value.

    Example:
        >>> from maif.envs import InstanceGenerator
        >>> paper = InstanceGenerator(10, 3, 2)
        >>> scattered = InstanceGenerator(10, num_agents=2, layout="scattered")
        >>> mix = InstanceMixture([paper, scattered], seed=1)
        >>> mix.num_agents, mix.max_map_size, mix.dynamic, mix.weights.tolist()
        (2, 10, False, [0.5, 0.5])
        >>> a, b = mix.sample(4), InstanceMixture(mix.generators, seed=1).sample(4)
        >>> bool((a == b).all())  # the same seed, the same instances
        True
    """

    def __init__(
        self,
        generators: Sequence,
        weights: Sequence[float] | torch.Tensor | None = None,
        seed: int | None = None,
    ) -> None:
        generators = list(generators)
        if not generators:
            raise ValueError("an InstanceMixture needs at least one component generator, got none")
        for k, gen in enumerate(generators):
            if not isinstance(gen, (InstanceGenerator, InstanceMixture, InstancePool)):
                raise ValueError(
                    f"component {k} is a {type(gen).__name__}, not an InstanceGenerator (or an "
                    "InstanceMixture or InstancePool)"
                )
        bounds = [tuple(gen._M) for gen in generators]  # each generator's checked (lo, hi)
        for k, b in enumerate(bounds):
            if b != bounds[0]:
                raise ValueError(
                    f"component {k} has num_agents={generators[k].num_agents!r} but component 0 "
                    f"has {generators[0].num_agents!r}: the instances of one batch share the "
                    "agent count, so every component needs the same num_agents"
                )
        self.generators = generators
        self._M = bounds[0]
        #: ``(smallest, largest)`` map size over the components, as ``InstanceGenerator._L``
        self._L = (min(gen._L[0] for gen in generators), max(gen._L[1] for gen in generators))
        #: the normalised component weights ``[K]`` (float64, summing to 1)
        self.weights = self._check_weights(weights, len(generators))
        cum = self.weights.cumsum(0)
        # no rounding gap at the top: u < 1 always finds a component of weight > 0
        cum[int((self.weights > 0).nonzero().max()) :] = 1.0
        self._cum = cum
        self.rng = torch.Generator()
        if seed is None:
            self.rng.seed()
        else:
            self.manual_seed(seed)
        self.seed = seed

    @staticmethod
    def _check_weights(weights, K: int) -> torch.Tensor:
        if weights is None:
            return torch.full((K,), 1.0 / K, dtype=torch.float64)
        w = torch.as_tensor(weights, dtype=torch.float64).flatten()
        shown = [float(x) for x in w]
        if w.numel() != K:
            raise ValueError(f"weights has {w.numel()} entries {shown} for {K} components")
        bad = [k for k in range(K) if not (math.isfinite(shown[k]) and shown[k] >= 0)]
        if bad:
            raise ValueError(
                f"weight of component {bad[0]} is {shown[bad[0]]}: weights must be finite and "
                f">= 0, got {shown}"
            )
        total = float(w.sum())
        if total <= 0:
            raise ValueError(f"weights sum to {total}: at least one must be > 0, got {shown}")
        return w / total

    # ------------------------------------------------------------------ what MAiFEnv reads
    @property
    def num_agents(self) -> int | tuple[int, int]:
        """The components' common agent count (an int, or its ``(lo, hi)`` range)."""
        lo, hi = self._M
        return lo if lo == hi else (lo, hi)

    @property
    def max_agents(self) -> int:
        return self._M[1]

    @property
    def map_size(self) -> tuple[int, int]:
        """``(smallest, largest)`` map size over the components."""
        return self._L

    @property
    def max_map_size(self) -> int:
        """The largest map of any component: every sampled grid is padded to it."""
        return self._L[1]

    @property
    def dynamic(self) -> bool:
        """Whether some component is dynamic (then every instance has the switch keys)."""
        return any(gen.dynamic for gen in self.generators)

    def manual_seed(self, seed: int | None) -> None:
        """Reseed the choice RNG with ``seed`` and component ``k`` with
        ``component_seed(seed, k)`` (``None``: all fresh). ``MAiFEnv.set_seed`` calls it."""
        if seed is None:
            self.rng.seed()
        else:
            self.rng.manual_seed(int(seed))
        for k, gen in enumerate(self.generators):
            gen.manual_seed(None if seed is None else component_seed(int(seed), k))

    # ------------------------------------------------------------------ sampling
    def choose(self, n: int) -> torch.Tensor:
        """``n`` component indices ``[n]`` int64 drawn with :attr:`weights` (advances the RNG)."""
        u = torch.rand(n, generator=self.rng, dtype=torch.float64)
        return torch.searchsorted(self._cum, u, right=True)

    def sample(self, n: int, num_agents: int | None = None) -> TensorDict:
        """Sample ``n`` instances (all with the same ``M``), each from a drawn component.

        ``M`` is ``num_agents``, else the components' count (a range is drawn once, from the
        mixture's RNG). Component ``k`` samples its ``n_k`` instances in one call,
        ``sample(n_k, num_agents=M)`` (its own RNG); they take the positions where ``k`` was
        drawn, in order. Grids are ``[n, H, H]`` with ``H`` =
        :attr:`max_map_size`.
        """
        if n < 1:
            raise ValueError(f"number of instances must be >= 1, got {n}")
        if num_agents is None:
            lo, hi = self._M
            M = int(torch.randint(lo, hi + 1, (1,), generator=self.rng)) if lo < hi else lo
        else:
            M = int(num_agents)
        choice = self.choose(n)
        H = self.max_map_size
        dynamic = self.dynamic
        parts, where = [], []
        for k, gen in enumerate(self.generators):
            idx = (choice == k).nonzero().squeeze(-1)
            if idx.numel() == 0:
                continue
            part = pad_grids(gen.sample(int(idx.numel()), num_agents=M), H)
            if dynamic and "goals_switch" not in part.keys():
                part = _without_switch(part)
            parts.append(part)
            where.append(idx)
        out = torch.cat(parts)
        order = torch.cat(where)
        return out[order.argsort()]

    def __repr__(self) -> str:
        comps = ", ".join(repr(g) for g in self.generators)
        return f"InstanceMixture([{comps}], weights={[round(float(w), 6) for w in self.weights]})"


def _without_switch(part: TensorDictBase) -> TensorDictBase:
    """Static instances in a batch with dynamic ones: ``goals_switch = goals``,
    ``switch_step = 0`` (``MAiFEnv`` never switches them; the metrics read the same goals)."""
    out = part.copy()
    out.set("goals_switch", part["goals"].clone())
    out.set("switch_step", torch.zeros(part.shape[0], dtype=torch.int64))
    return out
