"""Preference distributions ``Omega`` over the simplex.

A sampler is called as ``sampler(shape, device) -> [*shape, K]`` with rows on the simplex.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

__all__ = ["UniformSimplexSampler", "FixedPreferenceSampler"]


class UniformSimplexSampler:
    """Uniform on the simplex (Dirichlet(1)); for ``K = 2`` this is ``omega = (lam, 1 - lam)``
    with ``lam ~ U[0, 1)``.

    Args:
        num_objectives: ``K``.

    Example:
        >>> w = UniformSimplexSampler()((4, 3), torch.device("cpu"))
        >>> w.shape, bool(torch.allclose(w.sum(-1), torch.ones(4, 3)))
        (torch.Size([4, 3, 2]), True)
    """

    def __init__(self, num_objectives: int = 2) -> None:
        if num_objectives < 1:
            raise ValueError(f"num_objectives must be >= 1, got {num_objectives}")
        self.num_objectives = num_objectives

    def __call__(self, shape: Sequence[int], device: torch.device | None = None) -> torch.Tensor:
        shape = tuple(shape)
        if self.num_objectives == 2:
            lam = torch.rand(shape, device=device)
            return torch.stack([lam, 1 - lam], -1)
        e = -torch.log(torch.rand(*shape, self.num_objectives, device=device).clamp_min(1e-12))
        return e / e.sum(-1, keepdim=True)


class FixedPreferenceSampler:
    """Draws uniformly from a fixed list of preferences ``[P, K]`` (e.g. a grid).

    Example:
        >>> s = FixedPreferenceSampler(torch.tensor([[1.0, 0.0]]))
        >>> s((2,), None).tolist()
        [[1.0, 0.0], [1.0, 0.0]]
    """

    def __init__(self, preferences: torch.Tensor) -> None:
        preferences = torch.as_tensor(preferences, dtype=torch.float32)
        if preferences.ndim != 2 or not torch.allclose(
            preferences.sum(-1), torch.ones(len(preferences)), atol=1e-4
        ):
            raise ValueError("preferences must be [P, K] with rows summing to 1")
        self.preferences = preferences
        self.num_objectives = preferences.shape[-1]

    def __call__(self, shape: Sequence[int], device: torch.device | None = None) -> torch.Tensor:
        idx = torch.randint(len(self.preferences), tuple(shape))
        return self.preferences[idx].to(device)
