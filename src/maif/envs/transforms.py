"""TorchRL transforms for MAiF: the linear preference ``omega = (lam, 1 - lam)``.

Example:
    >>> from torchrl.envs import TransformedEnv
    >>> from maif.envs import InstanceGenerator, MAiFEnv, PreferenceTransform
    >>> env = TransformedEnv(
    ...     MAiFEnv(generator=InstanceGenerator(16, 4, 3, seed=0), batch_size=[2]),
    ...     PreferenceTransform(lam=0.3),
    ... )
    >>> env.reset()["preference"].tolist()
    [[0.30000001192092896, 0.699999988079071], [0.30000001192092896, 0.699999988079071]]
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Composite
from torchrl.envs import Transform

__all__ = ["PreferenceTransform"]


class PreferenceTransform(Transform):
    """Writes ``"preference"`` ``[B, 2]`` at reset and carries it through the episode.

    Args:
        lam: a fixed ``lam`` in ``[0, 1]`` (evaluation), or ``None`` to draw ``lam`` uniformly
            in ``[0, 1)`` for every env at each of its resets (training).
        seed: seed of the transform's own RNG (sampled mode).
        out_key: where to write the preference.
    """

    def __init__(self, lam: float | None = None, seed: int | None = None, out_key="preference"):
        if lam is not None and not 0.0 <= float(lam) <= 1.0:
            raise ValueError(f"preference lam must lie in [0, 1], got {lam}")
        super().__init__(in_keys=[], out_keys=[out_key])
        self.lam = None if lam is None else float(lam)
        self.rng = torch.Generator()
        if seed is None:
            self.rng.seed()
        else:
            self.rng.manual_seed(seed)

    def _draw(self, shape: torch.Size, device) -> torch.Tensor:
        if self.lam is None:
            lam = torch.rand(*shape, 1, generator=self.rng)
        else:
            lam = torch.full((*shape, 1), self.lam)
        return torch.cat([lam, 1 - lam], dim=-1).to(device)

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        key = self.out_keys[0]
        new = self._draw(tensordict_reset.batch_size, tensordict_reset.device)
        mask = tensordict.get("_reset", None) if tensordict is not None else None
        old = tensordict.get(key, None) if tensordict is not None else None
        if mask is not None and old is not None:
            new = torch.where(mask.reshape(*new.shape[:-1], 1), new, old)
        tensordict_reset.set(key, new)
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase):
        key = self.out_keys[0]
        next_tensordict.set(key, tensordict.get(key))
        return next_tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        observation_spec[self.out_keys[0]] = Bounded(
            0.0,
            1.0,
            (*observation_spec.shape, 2),
            dtype=torch.float32,
            device=observation_spec.device,
        )
        return observation_spec
