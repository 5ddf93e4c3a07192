"""Preference-conditioned mean-field policies built on the vector Q-network.

A policy is a :class:`~tensordict.nn.TensorDictSequential`::

    value network -> Scalarize (omega^T Q) -> GreedyAction -> [BoltzmannExploration | EpsilonGreedy]
        [-> YieldExploration] [-> EscapeExploration]

that reads ``MAiFEnv`` keys and writes ``("agents", "action")`` one-hot ``[B, M, A]`` int64 (or,
with ``action_space="categorical"``, the index ``[B, M]`` int64 that
``MAiFEnv(categorical_actions=True)`` takes, as torchrl's ``QValueModule``), so it plugs
straight into a torchrl ``Collector``. Exploration modules act only when the exploration type is
``RANDOM`` (the collector's default) or unset, and leave the greedy action under
``set_exploration_type(ExplorationType.DETERMINISTIC)``. Their ``step(n)`` advances an
annealing schedule, as with torchrl's ``EGreedyModule``.
"""

from __future__ import annotations

from typing import Literal

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from tensordict.utils import NestedKey
from torchrl.envs.utils import ExplorationType, exploration_type

from maif.modules.keys import (
    ACTION_KEY,
    ACTION_VALUE_KEY,
    CHOSEN_VALUE_KEY,
    GOAL_DISTANCE_KEY,
    GOAL_KEY,
    OBSERVATION_KEY,
    POSITION_KEY,
    PREFERENCE_KEY,
    SCALAR_VALUE_KEY,
    STILL_KEY,
)
from maif.objectives.schedules import ScheduledParameter, make_schedule
from maif.solvers.escape import StallEscape

ActionSpace = Literal["one-hot", "categorical"]

__all__ = [
    "scalarize",
    "Scalarize",
    "GreedyAction",
    "BoltzmannExploration",
    "EpsilonGreedy",
    "YieldExploration",
    "EscapeExploration",
    "exploration_module",
    "make_mfq_policy",
]


def _check_action_space(action_space: str) -> None:
    if action_space not in ("one-hot", "categorical"):
        raise ValueError(
            f"action_space must be 'one-hot' (MAiFEnv's default) or 'categorical' (for "
            f"MAiFEnv(categorical_actions=True)), got {action_space!r}"
        )


def _encode(idx: torch.Tensor, num_actions: int, action_space: str) -> torch.Tensor:
    """Index actions ``[...]`` int64 -> the written action (one-hot ``[..., A]`` or the index)."""
    if action_space == "categorical":
        return idx
    return torch.nn.functional.one_hot(idx, num_actions)


def _explores() -> bool:
    et = exploration_type()
    return et is None or et == ExplorationType.RANDOM


def scalarize(action_value: torch.Tensor, preference: torch.Tensor) -> torch.Tensor:
    """``omega^T Q``: ``[*B, (M,) A, K]`` and ``preference [*B, (M,) K]`` -> ``[*B, (M,) A]``.

    The preference is broadcast over every dim between its batch dims and the action dim.

    Example:
        >>> q = torch.ones(2, 3, 5, 2); q[..., 1] = 3.0
        >>> scalarize(q, torch.tensor([[0.5, 0.5], [1.0, 0.0]]))[:, 0, 0].tolist()
        [2.0, 1.0]
    """
    K = action_value.shape[-1]
    if preference.shape[-1] != K:
        raise ValueError(
            f"preference {tuple(preference.shape)} and action_value {tuple(action_value.shape)} "
            "disagree on the number of objectives"
        )
    extra = action_value.ndim - preference.ndim
    if extra < 1:
        raise ValueError(
            f"preference {tuple(preference.shape)} has more dims than action_value "
            f"{tuple(action_value.shape)} allows"
        )
    w = preference.reshape(*preference.shape[:-1], *([1] * extra), K).to(action_value.dtype)
    return (action_value * w).sum(-1)


class Scalarize(TensorDictModuleBase):
    """Writes ``omega^T Q`` ``[B, M, A]`` from the vector action values and the preference.

    Keyword Args:
        action_value_key: vector Q-values ``[B, M, A, K]``.
        preference_key: ``[B, K]``.
        out_key: where ``omega^T Q`` is written.

    Example:
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"preference": torch.tensor([[0.25, 0.75]]),
        ...     "agents": TensorDict({"action_value": torch.ones(1, 2, 5, 2)}, [1, 2])}, [1])
        >>> Scalarize()(td)["agents", "scalar_action_value"].shape
        torch.Size([1, 2, 5])
    """

    def __init__(
        self,
        *,
        action_value_key: NestedKey = ACTION_VALUE_KEY,
        preference_key: NestedKey = PREFERENCE_KEY,
        out_key: NestedKey = SCALAR_VALUE_KEY,
    ) -> None:
        super().__init__()
        self.in_keys = [action_value_key, preference_key]
        self.out_keys = [out_key]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        q = tensordict.get(self.in_keys[0])
        w = tensordict.get(self.in_keys[1])
        tensordict.set(self.out_keys[0], scalarize(q, w))
        return tensordict


class GreedyAction(TensorDictModuleBase):
    """Greedy one-hot action ``argmax_a omega^T Q`` (ties to the lowest index).

    Equivalent to torchrl's ``QValueModule(action_space="one-hot")`` except that ties give a
    strict one-hot vector (``QValueModule`` marks every tied maximum).

    Keyword Args:
        value_key: scalar action values ``[..., A]``.
        action_key: where the action is written.
        chosen_value_key: where ``omega^T Q`` of the chosen action ``[..., 1]`` is written.
        action_space: ``"one-hot"`` (int64 ``[..., A]``) or ``"categorical"`` (int64 index
            ``[...]``, for ``MAiFEnv(categorical_actions=True)``).

    Example:
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"agents": TensorDict(
        ...     {"scalar_action_value": torch.tensor([[[0., 2., 2., 1., 0.]]])}, [1, 1])}, [1])
        >>> GreedyAction()(td)["agents", "action"].tolist()
        [[[0, 1, 0, 0, 0]]]
    """

    def __init__(
        self,
        *,
        value_key: NestedKey = SCALAR_VALUE_KEY,
        action_key: NestedKey = ACTION_KEY,
        chosen_value_key: NestedKey = CHOSEN_VALUE_KEY,
        action_space: ActionSpace = "one-hot",
    ) -> None:
        super().__init__()
        _check_action_space(action_space)
        self.action_space = action_space
        self.in_keys = [value_key]
        self.out_keys = [action_key, chosen_value_key]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        v = tensordict.get(self.in_keys[0])
        idx = v.argmax(-1)
        tensordict.set(self.out_keys[0], _encode(idx, v.shape[-1], self.action_space))
        tensordict.set(self.out_keys[1], v.gather(-1, idx.unsqueeze(-1)))
        return tensordict


class _Annealed(TensorDictModuleBase):
    """Base of exploration modules with one annealed scalar buffer."""

    _param: str = ""

    def _init_schedule(
        self, init: float, end: float | None, annealing_num_steps: int, schedule: str
    ) -> None:
        self.register_buffer(self._param, torch.tensor(float(init)))
        end = init if end is None else end
        kind = "constant" if end == init else schedule
        self._scheduler = ScheduledParameter(
            self, self._param, make_schedule(kind, init, end, annealing_num_steps)
        )

    def step(self, frames: int = 1) -> None:
        """Advance the annealing schedule by ``frames`` steps."""
        self._scheduler.step(frames)


class BoltzmannExploration(_Annealed):
    """Samples ``a ~ softmax(beta * omega^T Q)`` per agent (paper eq. ``policy``).

    Args:
        beta_init: initial inverse temperature ``beta``.
        beta_end: final ``beta`` (``None``: constant).
        annealing_num_steps: steps from ``beta_init`` to ``beta_end``.

    Keyword Args:
        schedule: interpolation of ``beta`` (exponential by default: temperatures are scales).
        value_key: scalar action values ``[..., A]``.
        action_key: the action to overwrite.
        action_space: ``"one-hot"`` or ``"categorical"`` (as :class:`GreedyAction`).

    Example:
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"agents": TensorDict(
        ...     {"scalar_action_value": torch.zeros(4, 3, 5)}, [4, 3])}, [4])
        >>> explore = BoltzmannExploration(1.0, 10.0, annealing_num_steps=100)
        >>> explore(td)["agents", "action"].sum(-1).unique().tolist()
        [1]
        >>> explore.step(100); float(explore.beta)
        10.0
    """

    _param = "beta"

    def __init__(
        self,
        beta_init: float = 1.0,
        beta_end: float | None = None,
        annealing_num_steps: int = 1000,
        *,
        schedule: Literal["linear", "exponential", "cosine"] = "exponential",
        value_key: NestedKey = SCALAR_VALUE_KEY,
        action_key: NestedKey = ACTION_KEY,
        action_space: ActionSpace = "one-hot",
    ) -> None:
        super().__init__()
        if beta_init < 0 or (beta_end is not None and beta_end < 0):
            raise ValueError("beta must be >= 0")
        _check_action_space(action_space)
        self.action_space = action_space
        self.in_keys = [value_key]
        self.out_keys = [action_key]
        self._init_schedule(beta_init, beta_end, annealing_num_steps, schedule)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if not _explores():
            return tensordict
        v = tensordict.get(self.in_keys[0])
        logits = self.beta * v.detach().to(torch.float32)
        idx = torch.distributions.Categorical(logits=logits).sample()
        tensordict.set(self.out_keys[0], _encode(idx, v.shape[-1], self.action_space))
        return tensordict


class EpsilonGreedy(_Annealed):
    """Replaces each agent's action with a random one with probability ``epsilon``.

    The random action is uniform, or, with probability ``guide``, the first shortest-path move
    at the agent's own cell in action order (up, down, left, right; from the observation's
    direction channels 2-5), or a wait when no move lowers the distance (on the goal). The fixed
    order is one convention for the whole team: agents whose goals are a translate of their
    starts have the same shortest moves in open space, so guided agents move in lockstep and keep
    the formation. Guided exploration reaches the goals of large maps long before a uniform
    random walk does; it only changes the behaviour policy, not the Q-learning target.

    Args:
        eps_init: initial ``epsilon``.
        eps_end: final ``epsilon`` (``None``: constant).
        annealing_num_steps: steps from ``eps_init`` to ``eps_end``.

    Keyword Args:
        schedule: interpolation of ``epsilon``.
        guide: probability that a random action follows the shortest-path channels.
        action_key: the action to overwrite (one-hot ``[..., A]``, or an index ``[...]``).
        observation_key: the ``[..., 6, L, L]`` observation read when ``guide > 0``.
        action_space: ``"one-hot"`` or ``"categorical"`` (as :class:`GreedyAction`).
        num_actions: ``A`` of index actions (one-hot actions carry it in their last dim).

    Example:
        >>> from tensordict import TensorDict
        >>> a = torch.nn.functional.one_hot(torch.zeros(8, 2, dtype=torch.long), 5)
        >>> td = TensorDict({"agents": TensorDict({"action": a}, [8, 2])}, [8])
        >>> EpsilonGreedy(1.0)(td)["agents", "action"].shape
        torch.Size([8, 2, 5])
        >>> obs = torch.zeros(8, 2, 6, 9, 9, dtype=torch.uint8)
        >>> obs[:, :, 3, 4, 4] = obs[:, :, 5, 4, 4] = 1  # down and right are shortest
        >>> td["agents", "observation"] = obs
        >>> EpsilonGreedy(1.0, guide=1.0)(td)["agents", "action"].argmax(-1).unique().tolist()
        [1]
    """

    _param = "epsilon"

    def __init__(
        self,
        eps_init: float = 1.0,
        eps_end: float | None = None,
        annealing_num_steps: int = 1000,
        *,
        schedule: Literal["linear", "exponential", "cosine"] = "linear",
        guide: float = 0.0,
        action_key: NestedKey = ACTION_KEY,
        observation_key: NestedKey = OBSERVATION_KEY,
        action_space: ActionSpace = "one-hot",
        num_actions: int = 5,
    ) -> None:
        super().__init__()
        for name, e in (("epsilon", eps_init), ("epsilon", eps_end), ("guide", guide)):
            if e is not None and not 0.0 <= e <= 1.0:
                raise ValueError(f"{name} must lie in [0, 1], got {e}")
        _check_action_space(action_space)
        self.action_space = action_space
        self.num_actions = int(num_actions)
        self.guide = float(guide)
        self.in_keys = [action_key] + ([observation_key] if self.guide > 0 else [])
        self.out_keys = [action_key]
        self._init_schedule(eps_init, eps_end, annealing_num_steps, schedule)

    def _random_action(self, tensordict: TensorDictBase, shape: torch.Size, A: int, device):
        idx = torch.randint(A, shape, device=device)
        if self.guide > 0:
            obs = tensordict.get(self.in_keys[1])
            c = obs.shape[-1] // 2
            moves = obs[..., 2:6, c, c]  # up, down, left, right
            wait = (moves.sum(-1, keepdim=True) == 0).to(moves.dtype)
            shortest = torch.cat([moves, wait], -1).argmax(-1)  # the first shortest move
            use = torch.rand(shape, device=device) < self.guide
            idx = torch.where(use, shortest, idx)
        return idx

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if not _explores():
            return tensordict
        action = tensordict.get(self.in_keys[0])
        if self.action_space == "categorical":
            shape = action.shape
            idx = self._random_action(tensordict, shape, self.num_actions, action.device)
            flip = torch.rand(shape, device=action.device) < self.epsilon
            tensordict.set(self.out_keys[0], torch.where(flip, idx.to(action.dtype), action))
            return tensordict
        A = action.shape[-1]
        idx = self._random_action(tensordict, action.shape[:-1], A, action.device)
        rand = torch.nn.functional.one_hot(idx, A).to(action.dtype)
        flip = torch.rand(action.shape[:-1], device=action.device) < self.epsilon
        tensordict.set(self.out_keys[0], torch.where(flip.unsqueeze(-1), rand, action))
        return tensordict


class YieldExploration(TensorDictModuleBase):
    """Makes finished agents next to a stuck agent step aside with probability ``prob``.

    On its goal a wait costs nothing and any move costs, so the greedy policy and its
    epsilon-greedy or Boltzmann perturbations (guided ones wait on the goal) almost never move a
    finished agent. In a dense formation the last agents' shortest paths run through finished
    ones, and the replay data then never shows that stepping aside ends the episode (the
    "last-mile stall" of ``benchmarks/failure_modes.py``). This behaviour-only module gives
    every agent that is on its goal and 4-adjacent to an agent off its goal a uniformly random
    move (up, down, left or right; never a wait) with probability ``prob`` per step. It reads the
    env's ``position`` and ``goal_distance`` (state the network never sees), changes only the
    collected data, not the Q-learning target, and acts only when the exploration type is
    ``RANDOM`` or unset, as the other exploration modules.

    Args:
        prob: per-step probability that a blocking finished agent takes a random move.

    Keyword Args:
        action_key: the action to overwrite (one-hot ``[B, M, A]`` or an index ``[B, M]``).
        position_key: agents' cells ``[B, M, 2]``.
        goal_distance_key: BFS distance to the current goal ``[B, M, 1]``.
        action_space: ``"one-hot"`` or ``"categorical"`` (as :class:`GreedyAction`).

    Example:
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"agents": TensorDict({
        ...     "action": torch.nn.functional.one_hot(torch.full((1, 3), 4), 5),  # all wait
        ...     "position": torch.tensor([[[0, 0], [0, 1], [5, 5]]]),
        ...     "goal_distance": torch.tensor([[[0.0], [2.0], [0.0]]])}, [1, 3])}, [1])
        >>> YieldExploration(1.0)(td)["agents", "action"].argmax(-1)[0, 1:].tolist()  # 0 moves
        [4, 4]
        >>> bool(td["agents", "action"][0, 0, :4].sum() == 1)
        True
    """

    def __init__(
        self,
        prob: float,
        *,
        action_key: NestedKey = ACTION_KEY,
        position_key: NestedKey = POSITION_KEY,
        goal_distance_key: NestedKey = GOAL_DISTANCE_KEY,
        action_space: ActionSpace = "one-hot",
    ) -> None:
        super().__init__()
        if not 0.0 <= prob <= 1.0:
            raise ValueError(f"yield_prob must lie in [0, 1], got {prob}")
        _check_action_space(action_space)
        self.prob = float(prob)
        self.action_space = action_space
        self.in_keys = [action_key, position_key, goal_distance_key]
        self.out_keys = [action_key]

    @staticmethod
    def blocking(position: torch.Tensor, goal_distance: torch.Tensor) -> torch.Tensor:
        """``[B, M]`` bool: on its goal and 4-adjacent to an agent off its goal."""
        d = goal_distance.squeeze(-1)
        gap = (position.unsqueeze(-2) - position.unsqueeze(-3)).abs().sum(-1)  # [B, M, M]
        stuck_next = ((gap == 1) & (d > 0).unsqueeze(-2)).any(-1)
        return (d == 0) & stuck_next

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if not _explores() or self.prob == 0.0:
            return tensordict
        action = tensordict.get(self.in_keys[0])
        position = tensordict.get(self.in_keys[1])
        goal_distance = tensordict.get(self.in_keys[2])
        shape = position.shape[:-1]
        flip = self.blocking(position, goal_distance)
        flip &= torch.rand(shape, device=position.device) < self.prob
        move = torch.randint(4, shape, device=position.device)  # up, down, left, right
        if self.action_space == "categorical":
            tensordict.set(self.out_keys[0], torch.where(flip, move.to(action.dtype), action))
            return tensordict
        rand = torch.nn.functional.one_hot(move, action.shape[-1]).to(action.dtype)
        tensordict.set(self.out_keys[0], torch.where(flip.unsqueeze(-1), rand, action))
        return tensordict


class EscapeExploration(TensorDictModuleBase):
    """The stall escape (:class:`maif.solvers.escape.StallEscape`) as a behaviour policy.

    The execution-time escape lifts the 30-agent success of a trained policy sharply, but the
    pure policy never sees it work. This module makes the collectors act as the escape does:
    every agent off its goal that has not moved for ``patience`` steps, and every agent on its
    goal 4-adjacent to one, draws its action from ``softmax(beta * omega^T Q)`` (the
    ``Scalarize`` output) instead of the exploration's action. Unlike
    :class:`YieldExploration` (a random step aside next to *any* agent off its goal), it
    acts only in a real stall, and the moves it draws are the network's own ranking. It reads
    ``("agents", "still")``, which :class:`maif.envs.StillCounter` writes (the trainer adds the
    transform with ``exploration.escape``), and the env's positions and goals; it changes only
    the collected data, not the Q-learning target, and acts only when the exploration type is
    ``RANDOM`` or unset.

    Args:
        escape: the rule (its patience and beta).

    Keyword Args:
        action_key, scores_key: the action to overwrite and ``omega^T Q`` ``[B, M, A]``.
        position_key, goal_key, still_key: ``[B, M, 2]`` cells and goals, ``[B, M, 1]`` counts.
        action_space: ``"one-hot"`` or ``"categorical"`` (as :class:`GreedyAction`).

    Example:
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"agents": TensorDict({
        ...     "action": torch.nn.functional.one_hot(torch.full((1, 3), 4), 5),  # all wait
        ...     "scalar_action_value": torch.tensor([[[0.0, 0.0, 0.0, 9.0, 0.0]] * 3]),
        ...     "position": torch.tensor([[[0, 0], [0, 1], [5, 5]]]),
        ...     "goal": torch.tensor([[[0, 2], [0, 1], [5, 5]]]),
        ...     "still": torch.tensor([[[3], [9], [9]]])}, [1, 3])}, [1])
        >>> rule = EscapeExploration(StallEscape(patience=3, beta=10.0))
        >>> rule(td)["agents", "action"].argmax(-1).tolist()  # 0 stuck, 1 its seated neighbour
        [[3, 3, 4]]
    """

    def __init__(
        self,
        escape: StallEscape,
        *,
        action_key: NestedKey = ACTION_KEY,
        scores_key: NestedKey = SCALAR_VALUE_KEY,
        position_key: NestedKey = POSITION_KEY,
        goal_key: NestedKey = GOAL_KEY,
        still_key: NestedKey = STILL_KEY,
        action_space: ActionSpace = "one-hot",
    ) -> None:
        super().__init__()
        if not isinstance(escape, StallEscape):
            raise TypeError(
                f"escape must be a maif.solvers.escape.StallEscape, got {type(escape).__name__}"
            )
        _check_action_space(action_space)
        self.escape = escape
        self.action_space = action_space
        self.in_keys = [action_key, scores_key, position_key, goal_key, still_key]
        self.out_keys = [action_key]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if not _explores():
            return tensordict
        action_key, scores_key, position_key, goal_key, still_key = self.in_keys
        still = tensordict.get(still_key, None)
        if still is None:
            raise KeyError(
                f"EscapeExploration needs {still_key!r}: add maif.envs.StillCounter to the env "
                "(the trainer does with exploration.escape)"
            )
        action = tensordict.get(action_key)
        scores = tensordict.get(scores_key)
        categorical = self.action_space == "categorical"
        one_hot = torch.nn.functional.one_hot(action, scores.shape[-1]) if categorical else action
        where = (tensordict.get(position_key), tensordict.get(goal_key), still.squeeze(-1))
        out = self.escape.apply(one_hot, scores, *where)
        if out is not one_hot:
            out = out.argmax(-1).to(action.dtype) if categorical else out
            tensordict.set(self.out_keys[0], out)
        return tensordict


def exploration_module(policy: TensorDictModuleBase) -> _Annealed | None:
    """The annealed exploration module of a :func:`make_mfq_policy` policy (``None``: greedy).

    Example:
        >>> from maif.modules import make_mfq_value_network
        >>> net = make_mfq_value_network()
        >>> type(exploration_module(make_mfq_policy(net, yield_prob=0.1))).__name__
        'BoltzmannExploration'
        >>> exploration_module(make_mfq_policy(net, exploration="greedy")) is None
        True
    """
    for module in reversed(list(getattr(policy, "module", []))):
        if isinstance(module, _Annealed):
            return module
    return None


def make_mfq_policy(
    value_network: TensorDictModuleBase,
    *,
    exploration: Literal["greedy", "boltzmann", "epsilon"] = "boltzmann",
    beta_init: float = 1.0,
    beta_end: float | None = None,
    eps_init: float = 0.1,
    eps_end: float | None = None,
    guide: float = 0.0,
    yield_prob: float = 0.0,
    escape: StallEscape | None = None,
    annealing_num_steps: int = 1000,
    action_value_key: NestedKey = ACTION_VALUE_KEY,
    preference_key: NestedKey = PREFERENCE_KEY,
    action_key: NestedKey = ACTION_KEY,
    action_space: ActionSpace = "one-hot",
) -> TensorDictSequential:
    """``value network -> Scalarize -> GreedyAction [-> exploration]`` as one policy.

    Args:
        value_network: writes vector Q-values at ``action_value_key``.

    Keyword Args:
        exploration: ``"greedy"`` (evaluation), ``"boltzmann"`` (the paper) or ``"epsilon"``.
        beta_init, beta_end: Boltzmann inverse temperature schedule.
        eps_init, eps_end: epsilon-greedy schedule.
        guide: share of epsilon-greedy's random actions that follow the shortest-path channels.
        yield_prob: when > 0 (and not greedy), a :class:`YieldExploration` after the
            exploration: finished agents next to a stuck agent step aside with this probability.
        escape: when given (and not greedy), an :class:`EscapeExploration` last: the agents of
            a stall draw from ``softmax(escape.beta * omega^T Q)`` (the env needs
            :class:`maif.envs.StillCounter`).
        annealing_num_steps: steps of either schedule; :func:`exploration_module`'s
            ``step(n)`` advances it.
        action_value_key, preference_key, action_key: keys.
        action_space: ``"one-hot"`` (``MAiFEnv``'s default) or ``"categorical"`` (index actions
            for ``MAiFEnv(categorical_actions=True)``).

    Example:
        >>> from maif.modules import make_mfq_value_network
        >>> policy = make_mfq_policy(make_mfq_value_network(), exploration="greedy")
        >>> [type(m).__name__ for m in policy.module][-2:]
        ['Scalarize', 'GreedyAction']
    """
    modules: list[TensorDictModuleBase] = [
        value_network,
        Scalarize(action_value_key=action_value_key, preference_key=preference_key),
        GreedyAction(action_key=action_key, action_space=action_space),
    ]
    if exploration == "boltzmann":
        modules.append(
            BoltzmannExploration(
                beta_init,
                beta_end,
                annealing_num_steps,
                action_key=action_key,
                action_space=action_space,
            )
        )
    elif exploration == "epsilon":
        modules.append(
            EpsilonGreedy(
                eps_init,
                eps_end,
                annealing_num_steps,
                guide=guide,
                action_key=action_key,
                action_space=action_space,
            )
        )
    elif exploration != "greedy":
        raise ValueError(
            f"unknown exploration {exploration!r}; choose 'greedy', 'boltzmann' or 'epsilon'"
        )
    if yield_prob > 0 and exploration != "greedy":
        modules.append(
            YieldExploration(yield_prob, action_key=action_key, action_space=action_space)
        )
    if escape is not None and exploration != "greedy":
        modules.append(EscapeExploration(escape, action_key=action_key, action_space=action_space))
    return TensorDictSequential(*modules)
