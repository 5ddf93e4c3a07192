"""TorchRL transforms for MAiF: the preference ``omega = (lam, 1 - lam)`` and path shaping.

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

from maif.envs.dynamics import ACTION_DELTAS

__all__ = ["PreferenceTransform", "ShortestPathShaping"]


class PreferenceTransform(Transform):
    """Writes ``"preference"`` ``[B, 2]`` at reset and carries it through the episode.

    The preference is an input of preference-conditioned learners (MFC-EQ); the reward stays
    the 2-vector ``(c, -F^i)``. Stock TorchRL algorithms (DQN, VDN, QMIX, PPO, ...) need a
    scalar reward instead: their value estimators fail on ``[B, M, 2]`` with ``All input
    tensors (value, reward and done states) must share a unique shape``. TorchRL's own
    ``LineariseRewards(in_keys=[("agents", "reward")], weights=[lam, 1 - lam])`` turns it into
    ``lam * c - (1 - lam) * F^i`` of shape ``[B, M, 1]``, one fixed preference per run (the
    README's "Stock TorchRL algorithms on MAiF"; ``examples/torchrl_vdn.py``).

    Args:
        lam: a fixed ``lam`` in ``[0, 1]`` (evaluation), or ``None`` to draw ``lam`` uniformly
            in ``[0, 1)`` for every env at each of its resets (training).
        seed: seed of the transform's own RNG (sampled mode).
        out_key: where to write the preference.

    Example:
        The scalarised reward a stock algorithm trains on, at ``lam = 0.5``:

        >>> from torchrl.envs import LineariseRewards, TransformedEnv
        >>> from maif.envs import InstanceGenerator, MAiFEnv
        >>> env = TransformedEnv(
        ...     MAiFEnv(generator=InstanceGenerator(12, 3, 2, seed=0), batch_size=[1]),
        ...     LineariseRewards(in_keys=[("agents", "reward")], weights=[0.5, 0.5]),
        ... )
        >>> td = env.reset()
        >>> td["agents", "action"] = torch.nn.functional.one_hot(torch.tensor([[4, 4]]), 5)
        >>> env.step(td)["next", "agents", "reward"]  # waits off the goal, in formation
        tensor([[[-0.0375],
                 [-0.0375]]])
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


class ShortestPathShaping(Transform):
    """Adds ``kappa * (d_t - d_{t+1})`` to each agent's path objective (training only).

    ``d`` is the BFS distance to the agent's goal. It is read from the observation the agent
    acted on: a move along one of its shortest-path channels (2-5 at the centre cell) lowers
    ``d`` by one, any other move raises it by one (4-neighbour grids are bipartite), a wait or a
    reverted move keeps it. This is potential-based shaping with ``Phi = -kappa * d`` (Ng et
    al., 1999): it turns the sparse "reached the goal" signal into a dense one without changing
    which paths are shortest. It leaves the formation objective alone, and the env's metrics
    (success, makespan, F) are unaffected; only the reward the learner sees changes.

    Args:
        kappa: reward per cell of progress (``0.075``, the step cost, makes a shortest-path
            move free).

    Keyword Args:
        objective: index of the path objective in the reward vector.
        reward_key, observation_key, position_key: ``MAiFEnv`` keys.

    Example:
        >>> from torchrl.envs import TransformedEnv
        >>> from maif.envs import InstanceGenerator, MAiFEnv
        >>> inst = InstanceGenerator(12, 3, 2, seed=0).sample(1)
        >>> env = MAiFEnv(instances=inst, batch_size=[1])
        >>> env = TransformedEnv(env, ShortestPathShaping(0.075))
        >>> td = env.reset()
        >>> td["agents", "action"] = torch.nn.functional.one_hot(torch.tensor([[4, 4]]), 5)
        >>> env.step(td)["next", "agents", "reward"][..., 0].tolist()  # waits off the goal
        [[-0.07500000298023224, -0.07500000298023224]]
    """

    def __init__(
        self,
        kappa: float,
        *,
        objective: int = 0,
        reward_key=("agents", "reward"),
        observation_key=("agents", "observation"),
        position_key=("agents", "position"),
    ) -> None:
        if not kappa >= 0:
            raise ValueError(f"shaping kappa must be >= 0, got {kappa}")
        super().__init__(in_keys=[observation_key, position_key], out_keys=[reward_key])
        self.kappa = float(kappa)
        self.objective = int(objective)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase):
        obs_key, pos_key = self.in_keys
        obs = tensordict.get(obs_key)
        c = obs.shape[-1] // 2
        shortest = obs[..., 2:6, c, c].bool()  # [*B, M, 4]
        delta = next_tensordict.get(pos_key) - tensordict.get(pos_key)  # [*B, M, 2]
        moved = delta.abs().sum(-1) > 0
        moves = ACTION_DELTAS[:4].to(delta.device)  # up, down, left, right: channels 2..5
        along = ((delta.unsqueeze(-2) == moves).all(-1) & shortest).any(-1)
        progress = torch.where(along, 1.0, -1.0) * moved  # d_t - d_{t+1}
        reward = next_tensordict.get(self.out_keys[0]).clone()
        reward[..., self.objective] += self.kappa * progress.to(reward.dtype)
        next_tensordict.set(self.out_keys[0], reward)
        return next_tensordict
