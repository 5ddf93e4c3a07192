"""TorchRL transforms for MAiF: the preference ``omega = (lam, 1 - lam)``, path shaping and the
agents' stall counters.

:class:`ShortestPathShaping` is the exact potential-based shaping of DESIGN §1;
:class:`ProgressBonus` is the older undiscounted bonus that trained the shipped model;
:class:`StillCounter` counts the steps each agent has stayed in its cell (for the stall escape
as a behaviour policy, :class:`maif.modules.EscapeExploration`).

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

import operator

import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import Transform

from maif.envs.dynamics import ACTION_DELTAS

__all__ = [
    "PreferenceTransform",
    "ProgressBonus",
    "ShortestPathShaping",
    "StillCounter",
    "find_shaping",
    "preference_low",
]


class PreferenceTransform(Transform):
    """Writes ``"preference"`` ``[B, 2]`` at reset and carries it through the episode.

    The preference is an input of preference-conditioned learners (MFC-EQ); the reward stays
    the 2-vector ``(c, -F^i)``. Stock TorchRL algorithms (DQN, VDN, QMIX, PPO, ...) need a
    scalar reward instead: their value estimators fail on ``[B, M, 2]`` with ``All input
    tensors (value, reward and done states) must share a unique shape``. TorchRL's own
    ``LineariseRewards(in_keys=[("agents", "reward")], weights=[lam, 1 - lam])`` turns it into
    ``lam * c - (1 - lam) * F^i`` of shape ``[B, M, 1]``, one fixed preference per run (the
    README's "Stock TorchRL algorithms on MAiF"; ``examples/torchrl_vdn.py``).

    **Preference curriculum** (sampled mode). ``lam = low + (1 - low) * u`` with
    ``u ~ U[0, 1)``, so ``lam ~ U[low, 1)``: a high ``low`` starts training on preferences where
    moving pays (the path objective dominates), and the range widens as ``low`` goes linearly
    from ``low_start`` to ``low_end`` over ``widen_frames`` schedule frames (``0``: ``low``
    stays ``low_start``). The schedule position :attr:`frames` starts at ``start_frames`` and
    grows by ``frame_scale`` per frame this transform sees (one frame = one env of the batch
    stepping once). With ``frame_scale = n`` for each of ``n`` workers that collect equal
    shares, it counts the frames of all of them: the trainer passes its own frame count as
    ``start_frames`` whenever it builds collectors, so a rebuilt or resumed collector continues
    the schedule. The defaults (``low = 0``) draw exactly ``u``, the same numbers as without a
    curriculum.

    Args:
        lam: a fixed ``lam`` in ``[0, 1]`` (evaluation), or ``None`` to draw ``lam`` for every
            env at each of its resets (training), uniformly in ``[low, 1)``.
        seed: seed of the transform's own RNG (sampled mode).
        out_key: where to write the preference.

    Keyword Args:
        low_start: the lower bound ``low`` of the sampled ``lam`` at schedule frame 0, in
            ``[0, 1)``.
        low_end: the bound after ``widen_frames`` schedule frames, in ``[0, low_start]``.
        widen_frames: schedule frames over which ``low`` goes linearly ``low_start ->
            low_end`` (``>= 0``; ``0`` keeps ``low = low_start``).
        start_frames: the schedule position at construction (``>= 0``).
        frame_scale: schedule frames per frame seen (``>= 1``).

    Raises:
        ValueError: a bound outside ``[0, 1)``, ``low_end > low_start``, a negative frame count,
            ``frame_scale < 1``, or a curriculum beside a fixed ``lam``.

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

        A curriculum from ``lam ~ U[0.8, 1)`` widening to ``U[0, 1)`` over 100 frames:

        >>> env = TransformedEnv(
        ...     MAiFEnv(generator=InstanceGenerator(12, 3, 2, seed=0), batch_size=[4]),
        ...     PreferenceTransform(seed=0, low_start=0.8, widen_frames=100),
        ... )
        >>> bool((env.reset()["preference"][:, 0] >= 0.8).all())
        True
        >>> _ = env.rollout(5, break_when_any_done=False)  # 5 steps of 4 envs: 20 frames
        >>> env.transform.frames, round(env.transform.low, 4)
        (20, 0.64)
        >>> resumed = PreferenceTransform(low_start=0.8, widen_frames=100, start_frames=50)
        >>> round(resumed.low, 4)
        0.4
    """

    def __init__(
        self,
        lam: float | None = None,
        seed: int | None = None,
        out_key="preference",
        *,
        low_start: float = 0.0,
        low_end: float = 0.0,
        widen_frames: int = 0,
        start_frames: int = 0,
        frame_scale: int = 1,
    ):
        if lam is not None and not 0.0 <= float(lam) <= 1.0:
            raise ValueError(f"preference lam must lie in [0, 1], got {lam}")
        for name, value in (("low_start", low_start), ("low_end", low_end)):
            if not 0.0 <= float(value) < 1.0:
                raise ValueError(
                    f"PreferenceTransform {name} (a lower bound of the sampled lam) must lie in "
                    f"[0, 1), got {value}"
                )
        if float(low_end) > float(low_start):
            raise ValueError(
                f"PreferenceTransform low_end={low_end} exceeds low_start={low_start}: the "
                "curriculum widens lam's range [low, 1), so low_end must be <= low_start"
            )
        widen_frames = _frame_count("widen_frames", widen_frames, 0)
        start_frames = _frame_count("start_frames", start_frames, 0)
        frame_scale = _frame_count("frame_scale", frame_scale, 1)
        if lam is not None and (low_start > 0 or low_end > 0 or widen_frames > 0):
            raise ValueError(
                f"PreferenceTransform low_start={low_start}, low_end={low_end}, "
                f"widen_frames={widen_frames} bound the sampled lam, but lam={lam} is fixed "
                "(pass lam=None to sample it)"
            )
        super().__init__(in_keys=[], out_keys=[out_key])
        self.lam = None if lam is None else float(lam)
        self.low_start, self.low_end = float(low_start), float(low_end)
        self.widen_frames, self.frame_scale = widen_frames, frame_scale
        #: the schedule position: ``start_frames`` plus ``frame_scale`` per frame seen
        self.frames = start_frames
        self.rng = torch.Generator()
        if seed is None:
            self.rng.seed()
        else:
            self.rng.manual_seed(seed)

    @property
    def low(self) -> float:
        """The current lower bound of the sampled ``lam`` (at schedule position :attr:`frames`)."""
        return preference_low(self.frames, self.low_start, self.low_end, self.widen_frames)

    def _draw(self, shape: torch.Size, device) -> torch.Tensor:
        if self.lam is None:
            low = self.low
            lam = low + (1.0 - low) * torch.rand(*shape, 1, generator=self.rng)  # low=0: u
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
        self.frames += self.frame_scale * next_tensordict.batch_size.numel()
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


def preference_low(frames: int, low_start: float, low_end: float = 0.0, widen: int = 0) -> float:
    """Lower bound of the sampled ``lam`` after ``frames`` frames of a preference curriculum.

    Linear from ``low_start`` (frame 0) to ``low_end`` (frame ``widen`` and after); ``widen = 0``
    keeps ``low_start``. The schedule of :class:`PreferenceTransform`.

    Example:
        >>> [round(preference_low(f, 0.8, 0.0, 100), 4) for f in (0, 50, 100, 150)]
        [0.8, 0.4, 0.0, 0.0]
    """
    if widen <= 0:
        return float(low_start)
    return low_start + (low_end - low_start) * min(frames / widen, 1.0)


def _frame_count(name: str, value, minimum: int) -> int:
    try:
        count = operator.index(value)
    except TypeError:
        count = None
    if count is None or count < minimum:
        raise ValueError(
            f"PreferenceTransform {name} must be an integer >= {minimum}, got {value!r}"
        )
    return count


class ShortestPathShaping(Transform):
    """Exact potential-based path shaping: ``c' = c + kappa * (d_t - gamma * d_{t+1})``.

    ``d`` is ``("agents", "goal_distance")``, the BFS distance from each agent's cell to its
    *current* goal that ``MAiFEnv`` writes (DESIGN §1, §3), with ``d_{t+1} = 0`` on the
    terminating step. This is Ng, Harada & Russell's (1999) shaping with the potential
    ``Phi = -kappa * d`` (a function of the state, including the goals after a formation
    switch), so the optimal policy of every preference is unchanged, provided ``gamma`` is the
    learner's discount (the trainer checks that ``gamma`` equals ``loss.gamma``). Along any
    episode of ``T`` steps the shaped discounted return of agent ``j`` differs from the
    unshaped one by ``kappa * (d^j_0 - gamma^T d^j_T)`` (``d_T = 0`` when it terminated). It
    leaves the formation objective alone, and the env's metrics are unaffected. Training only.

    Args:
        kappa: reward per unit of potential (>= 0).

    Keyword Args:
        gamma: the learner's discount, in ``(0, 1]`` (required: a wrong one breaks the
            invariance).
        objective: index of the path objective in the reward vector.
        reward_key, distance_key: ``MAiFEnv``'s group keys.
        terminated_key: the root ``[*B, 1]`` flag under ``"next"``.

    Example:
        >>> from torchrl.envs import TransformedEnv
        >>> from maif.envs import MAiFEnv, instances_from_maps, parse_actions
        >>> env = MAiFEnv(instances=instances_from_maps("a..A"), batch_size=[1])
        >>> env = TransformedEnv(env, ShortestPathShaping(1.0, gamma=0.5))
        >>> td = env.reset()
        >>> td["agents", "goal_distance"].tolist()
        [[[3.0]]]
        >>> td["agents", "action"] = parse_actions("R")
        >>> c = env.step(td)["next", "agents", "reward"][0, 0, 0].item()
        >>> round(c, 4)  # -0.075 + 1.0 * (3 - 0.5 * 2)
        1.925
    """

    def __init__(
        self,
        kappa: float,
        *,
        gamma: float,
        objective: int = 0,
        reward_key=("agents", "reward"),
        distance_key=("agents", "goal_distance"),
        terminated_key="terminated",
    ) -> None:
        if not kappa >= 0:
            raise ValueError(f"shaping kappa must be >= 0, got {kappa}")
        if not 0.0 < gamma <= 1.0:
            raise ValueError(
                f"shaping gamma (the learner's discount) must lie in (0, 1], got {gamma}"
            )
        super().__init__(in_keys=[distance_key, terminated_key], out_keys=[reward_key])
        self.kappa = float(kappa)
        self.gamma = float(gamma)
        self.objective = int(objective)

    def check_gamma(self, gamma: float) -> None:
        """Raise ``ValueError`` unless ``gamma`` (the learner's discount) is this transform's."""
        if abs(float(gamma) - self.gamma) > 1e-6:  # the loss keeps gamma in float32
            raise ValueError(
                f"ShortestPathShaping uses gamma={self.gamma} but the learner discounts with "
                f"gamma={float(gamma):.6g}: potential-based shaping needs the learner's discount"
            )

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase):
        dist_key, term_key = self.in_keys
        d_t = tensordict.get(dist_key, None)
        d_next = next_tensordict.get(dist_key, None)
        if d_t is None or d_next is None:
            raise KeyError(
                f"ShortestPathShaping needs {dist_key!r} before and after the step "
                "(MAiFEnv writes it; keep it when selecting keys)"
            )
        terminated = next_tensordict.get(term_key)  # [*B, 1]
        d_next = d_next.masked_fill(terminated.unsqueeze(-2), 0.0)  # d_{t+1} = 0 at the end
        bonus = self.kappa * (d_t - self.gamma * d_next)  # [*B, M, 1]
        reward = next_tensordict.get(self.out_keys[0]).clone()
        reward[..., self.objective] += bonus[..., 0].to(reward.dtype)
        next_tensordict.set(self.out_keys[0], reward)
        return next_tensordict


def find_shaping(env) -> list[Transform]:
    """The :class:`ShortestPathShaping` transforms of a (possibly nested) ``TransformedEnv``."""
    found = []
    while env is not None:
        transform = getattr(env, "transform", None)
        if transform is not None:
            parts = list(transform) if hasattr(transform, "__iter__") else [transform]
            found += [t for t in parts if isinstance(t, ShortestPathShaping)]
        env = getattr(env, "base_env", None)
    return found


class ProgressBonus(Transform):
    """The undiscounted progress bonus ``kappa * (d_t - d_{t+1})`` (the shipped model's shaping).

    Kept because ``experiment=default`` (which trained ``src/maif/checkpoints/mfceq.pt``) used
    it as ``env.shaping_kind=progress``. It is potential-based only for ``gamma = 1``: under the
    learner's ``gamma < 1`` it rewards every cell of progress the same wherever it happens, so
    it can change which policy is optimal; prefer :class:`ShortestPathShaping`.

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
        >>> env = TransformedEnv(env, ProgressBonus(0.075))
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


class StillCounter(Transform):
    """Writes ``("agents", "still")`` ``[*B, M, 1]`` int64: the steps each agent has stayed in its
    cell.

    0 at reset (a partial reset, ``"_reset"``, zeroes only the envs it resets); after a step,
    the count goes up by one where the agent's ``("agents", "position")`` is unchanged
    (waiting, blocked by an obstacle or the map edge, or sent back by a collision) and back to
    0 where it moved. The same count :func:`maif.solvers.rollout.policy_rollout` keeps for the
    execution-time stall escape, written where a collector's behaviour policy can read it
    (:class:`maif.modules.EscapeExploration`). It never changes the dynamics, the rewards or
    any other key.

    Keyword Args:
        position_key: the agents' cells ``[*B, M, 2]`` (``MAiFEnv`` writes them).
        out_key: where the count is written.

    Example:
        >>> from torchrl.envs import TransformedEnv
        >>> from maif.envs import MAiFEnv, instances_from_maps, parse_actions
        >>> grid = "a#.\\n..A"  # agent a at (0, 0), its goal A at (1, 2)
        >>> env = TransformedEnv(MAiFEnv(instances=instances_from_maps(grid), batch_size=[1]),
        ...     StillCounter())
        >>> td = env.reset()
        >>> counts = []
        >>> for move in "RWD":  # blocked by '#', waits, moves down
        ...     td["agents", "action"] = parse_actions(move)
        ...     td = env.step(td)["next"]
        ...     counts.append(td["agents", "still"].item())
        >>> counts
        [1, 2, 0]
    """

    def __init__(
        self,
        *,
        position_key=("agents", "position"),
        out_key=("agents", "still"),
    ) -> None:
        super().__init__(in_keys=[position_key], out_keys=[out_key])

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        key = self.out_keys[0]
        position = tensordict_reset.get(self.in_keys[0])
        new = torch.zeros((*position.shape[:-1], 1), dtype=torch.int64, device=position.device)
        mask = tensordict.get("_reset", None) if tensordict is not None else None
        old = tensordict.get(key, None) if tensordict is not None else None
        if mask is not None and old is not None:
            keep = ~mask.reshape(*mask.shape[: len(tensordict.batch_size)], 1, 1)
            new = torch.where(keep, old, new)
        tensordict_reset.set(key, new)
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase):
        position_key, key = self.in_keys[0], self.out_keys[0]
        before = tensordict.get(position_key, None)
        count = tensordict.get(key, None)
        if before is None or count is None:
            raise KeyError(
                f"StillCounter needs {position_key!r} and {key!r} in the step's input (keep "
                "them when selecting keys; the count is written at reset)"
            )
        after = next_tensordict.get(position_key)
        stayed = (after == before).all(-1, keepdim=True)
        next_tensordict.set(key, torch.where(stayed, count + 1, torch.zeros_like(count)))
        return next_tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        position = observation_spec[self.in_keys[0]]
        observation_spec[self.out_keys[0]] = Unbounded(
            (*position.shape[:-1], 1), dtype=torch.int64, device=position.device
        )
        return observation_spec
