"""Draw training instances from a fixed instance set (issue 15).

:class:`InstancePool` offers what ``MAiFEnv``'s sampled mode and :class:`~maif.envs.InstanceMixture`
use of a generator (``num_agents``, ``map_size``, ``max_map_size``, ``dynamic``,
:meth:`~InstancePool.sample`, :meth:`~InstancePool.manual_seed`), but each instance it returns is
one of a stored set (DESIGN §2), drawn uniformly with replacement from its own seeded RNG. A
curriculum level lists such sets (``LevelConfig.instances``) to train on instances no generator
draws: hard starts cut from a policy's failed rollouts, MovingAI scenarios, a user's own maps.

Example:
    >>> from maif.envs import InstanceGenerator, InstanceMixture, InstancePool, MAiFEnv
    >>> pool = InstancePool(InstanceGenerator(12, 3, 3, seed=0).sample(5), seed=0)
    >>> pool.num_agents, pool.max_map_size, pool.sample(4)["starts"].shape
    (3, 12, torch.Size([4, 3, 2]))
    >>> mix = InstanceMixture([InstanceGenerator(16, 3, 3), pool], weights=[1, 1], seed=0)
    >>> MAiFEnv(generator=mix, batch_size=[2]).rollout(3)["agents", "observation"].shape
    torch.Size([2, 3, 3, 6, 9, 9])
"""

from __future__ import annotations

from pathlib import Path

import torch
from tensordict import TensorDictBase

from maif.data.instances import load_instances, validate_instances

__all__ = ["InstancePool"]


class InstancePool:
    """Samples instances uniformly, with replacement, from one stored instance set.

    Args:
        instances: an instance set ``[N]`` or a directory written by
            :func:`maif.data.save_instances`; it is validated once and never modified (every
            :meth:`sample` returns copies).
        seed: seeds the draws (``None``: a fresh seed); :meth:`manual_seed` reseeds.

    Raises:
        ValueError: an empty or invalid set (naming the instance and agent, as
            :func:`maif.data.validate_instances` does), or a set of non-square maps.

    Example:
        >>> from maif.envs import InstanceGenerator
        >>> pool = InstancePool(InstanceGenerator(12, 3, 3, seed=0).sample(5), seed=1)
        >>> a, b = pool.sample(6), InstancePool(pool.instances, seed=1).sample(6)
        >>> bool((a == b).all())  # the same seed, the same draws
        True
    """

    def __init__(self, instances: TensorDictBase | str | Path, seed: int | None = None) -> None:
        self.source = str(instances) if isinstance(instances, (str, Path)) else "an instance set"
        if isinstance(instances, (str, Path)):
            instances = load_instances(instances)
        else:
            validate_instances(instances)
        if instances.shape[0] == 0:
            raise ValueError(f"InstancePool needs a non-empty instance set, {self.source} is empty")
        H, W = instances["grid"].shape[-2:]
        if H != W:
            raise ValueError(
                f"InstancePool needs square maps (the env pads grids to L x L), {self.source} "
                f"has {H} x {W}"
            )
        self.instances = instances.to("cpu")
        M = int(instances["starts"].shape[1])
        self._M = (M, M)  # as InstanceGenerator._M / _L: the (smallest, largest) bounds
        self._L = (int(H), int(H))
        self.rng = torch.Generator()
        self.manual_seed(seed)

    @property
    def num_agents(self) -> int:
        """The set's agent count."""
        return self._M[0]

    @property
    def max_agents(self) -> int:
        return self._M[1]

    @property
    def map_size(self) -> int:
        """The set's map size ``L`` (its maps are ``L x L``)."""
        return self._L[0]

    @property
    def max_map_size(self) -> int:
        return self._L[1]

    @property
    def dynamic(self) -> bool:
        """Whether the set's instances carry a formation switch."""
        return "goals_switch" in self.instances.keys()

    def __len__(self) -> int:
        return int(self.instances.shape[0])

    def manual_seed(self, seed: int | None) -> None:
        """Reseed the draws (``None``: a fresh seed)."""
        if seed is None:
            self.rng.seed()
        else:
            self.rng.manual_seed(int(seed))

    def sample(self, n: int, num_agents: int | None = None) -> TensorDictBase:
        """``n`` instances drawn uniformly with replacement (copies; the set is not modified).

        Raises:
            ValueError: ``n < 1``, or a ``num_agents`` other than the set's.
        """
        if n < 1:
            raise ValueError(f"number of instances must be >= 1, got {n}")
        if num_agents is not None and int(num_agents) != self.num_agents:
            raise ValueError(
                f"{self.source} holds instances of {self.num_agents} agents, asked for {num_agents}"
            )
        idx = torch.randint(len(self), (n,), generator=self.rng)
        return self.instances[idx]  # indexing by a tensor copies

    def __repr__(self) -> str:
        return f"InstancePool({self.source}, {len(self)} instances of {self.num_agents} agents)"
