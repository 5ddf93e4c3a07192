"""``EnvelopeMeanFieldLoss``: the MFC-EQ loss (mean-field control + envelope Q-learning).

For a transition ``(s, a, r, s')`` of a team of ``M`` agents and a preference ``omega``, the
paper's operator (eq. ``operator``) gives the vector target

``y = sum_j r^j + gamma * (1 - terminated) * sum_j Q_tgt(s'^j, a*^j, abar'^j, omega*)``

where ``(omega*, a*)`` maximise the scalarised team value
``max_{omega'} sum_j max_{a^j} omega^T Q(s'^j, a^j, abar'^j, omega')`` over the candidate
preferences ``omega'``. Double Q-learning chooses ``(omega*, a*)`` with the online network and
evaluates the vector with the target network (``double_q=True``); otherwise the target network
does both. The loss is ``L = (1 - zeta) L_A + zeta L_B`` with ``L_A = ||y - Qhat||^2``,
``L_B = |omega^T (y - Qhat)|`` and ``Qhat = sum_j Q(s^j, a^j, abar^j, omega)``.

n-step transitions. A transition with ``steps_to_next_obs = k`` (written by
:class:`~maif.objectives.NStepReturns`) carries the discounted ``k``-step reward sum, the state
``k`` steps on and that step's ``terminated``; its target uses ``gamma^k`` in place of
``gamma``. Without the entry ``k = 1``.

Preferences. For each transition the loss draws ``num_preferences`` preferences from ``Omega``
(``preference_sampler``) and, with ``include_own_preference=True``, adds the transition's own
``"preference"``. The same ``P`` preferences serve as the training preferences ``omega`` and as
the envelope candidates ``omega'`` for that transition (as envelope Q-learning does).

Efficiency. When the value network is a :class:`~tensordict.nn.TensorDictSequential`, its
leading modules that do not read the preference (the state encoder) run once per state, and
only the rest (the head) runs under the ``P`` preferences. When that rest is one module whose
network has ``forward_preferences(state, mean_action, preferences [N, P, K])`` (as
:class:`~maif.modules.PreferenceConditionedHead`), the ``P`` preferences go to it in one call,
which computes the state part of its first layer once per state instead of ``P`` times.
Mixed precision is the network's business (:func:`maif.modules.set_precision`): its stages
return float32, so the envelope's maximisation, the targets and the loss are float32.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModuleBase, TensorDictSequential, dispatch
from tensordict.utils import NestedKey
from torch import nn
from torchrl.objectives.common import LossModule
from torchrl.objectives.utils import ValueEstimators, default_value_kwargs
from torchrl.objectives.value import TD0Estimator, ValueEstimatorBase

from maif.objectives.preferences import UniformSimplexSampler
from maif.objectives.reduction import TeamSum

__all__ = ["EnvelopeMeanFieldLoss"]

logger = logging.getLogger(__name__)

PreferenceSampler = Callable[[Sequence[int], torch.device | None], torch.Tensor]


def _value_bounds(value_max: Sequence[float | None] | None) -> torch.Tensor | None:
    """``value_max`` as a ``[K]`` tensor (``inf`` where unbounded), or ``None``."""
    if value_max is None:
        return None
    bounds = [float("inf") if b is None else float(b) for b in value_max]
    if not bounds or any(b != b for b in bounds):
        raise ValueError(f"value_max must list one bound (or None) per objective, got {value_max}")
    return torch.tensor(bounds)


def _gather_actions(q: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """``q [..., A, K]`` at action ``index [...]`` -> ``[..., K]``."""
    idx = index[..., None, None].expand(*index.shape, 1, q.shape[-1])
    return q.gather(-2, idx).squeeze(-2)


class EnvelopeMeanFieldLoss(LossModule):
    """Envelope mean-field Q-learning loss with the homotopy ``(1 - zeta) L_A + zeta L_B``.

    Args:
        value_network: a tensordict module writing vector Q-values ``[*B, M, A, K]`` at
            ``action_value`` from the agents' inputs and ``"preference"``
            (e.g. :func:`maif.modules.make_mfq_value_network`).

    Keyword Args:
        num_preferences: ``N_omega``, preferences drawn from ``Omega`` per transition.
        preference_sampler: ``Omega``; ``sampler(shape, device) -> [*shape, K]``. Default:
            :class:`~maif.objectives.preferences.UniformSimplexSampler` (``lam ~ U[0, 1)``).
        include_own_preference: add the transition's own preference to the ``P`` preferences.
        double_q: choose ``(omega*, a*)`` with the online network, evaluate with the target.
        team_reduction: per-agent ``[..., M, K]`` -> team ``[..., K]`` (default
            :class:`~maif.objectives.reduction.TeamSum`). Rewards are always summed.
        zeta: initial homotopy weight (a buffer; step it with
            :class:`~maif.objectives.schedules.HomotopySchedule` or set ``loss.zeta = x``).
        reduction: ``"mean"``, ``"sum"`` or ``"none"`` over transitions.
        use_prioritized_weights: use ``priority_weight`` from the input when present
            (``"auto"``), always (``True``) or never (``False``).
        check_inputs: validate shapes and that preferences lie on the simplex.
        value_max: per objective, an upper bound of every agent's return (``None``: unbounded),
            e.g. ``(None, 0.0)`` for MAiF, whose formation reward ``-F^i`` is never positive.
            The envelope target clips the target and the selecting network's per-agent vector
            values to it, so a value that drifted above what any return can reach is not
            bootstrapped (nor picked by the envelope's max). Default: no bound.

    The output holds ``loss_a = (1 - zeta) L_A`` and ``loss_b = zeta L_B`` (their sum is ``L``;
    torchrl trainers sum the ``loss*`` entries), the unweighted ``l_a``, ``l_b`` and ``zeta``
    (detached). The input gets ``td_error`` ``[*B]``: each transition's detached loss, averaged
    over its preferences, for a prioritized sampler.

    Example:
        >>> from tensordict import TensorDict
        >>> from torchrl.objectives import SoftUpdate
        >>> from maif.modules import make_mfq_value_network
        >>> loss = EnvelopeMeanFieldLoss(make_mfq_value_network(), num_preferences=4)
        >>> _ = loss.make_value_estimator(gamma=0.95)
        >>> updater = SoftUpdate(loss, tau=0.01)
        >>> B, M = 3, 2
        >>> def agents():
        ...     return TensorDict({
        ...         "observation": torch.zeros(B, M, 6, 9, 9, dtype=torch.uint8),
        ...         "relative_position": torch.zeros(B, M, M, 4),
        ...         "mean_action": torch.zeros(B, M, 5)}, [B, M])
        >>> data = TensorDict({"preference": torch.tensor([[0.5, 0.5]] * B), "agents": agents(),
        ...     "next": TensorDict({"agents": agents(), "terminated": torch.zeros(B, 1, dtype=bool),
        ...                         "done": torch.zeros(B, 1, dtype=bool)}, [B])}, [B])
        >>> data["agents", "action"] = torch.nn.functional.one_hot(torch.zeros(B, M).long(), 5)
        >>> data["next", "agents", "reward"] = torch.zeros(B, M, 2)
        >>> out = loss(data)
        >>> sorted(out.keys())
        ['l_a', 'l_b', 'loss_a', 'loss_b', 'zeta']
        >>> data["td_error"].shape
        torch.Size([3])
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable tensordict keys (``set_keys(name=key)``).

        Attributes:
            preference: the transition's preference ``[*B, K]`` (read; overwritten in a copy to
                evaluate the value network under other preferences). Must be an in-key of the
                value network.
            action: one-hot joint action ``[*B, M, A]``.
            action_value: where the value network writes vector Q-values ``[*B, M, A, K]``.
            reward: per-agent vector reward ``[*B, M, K]``, read under ``"next"``.
            done: read under ``"next"`` (passed to the value estimator).
            terminated: read under ``"next"``; no bootstrap where it is set. Truncated
                transitions bootstrap.
            priority: written: per-transition priority ``[*B]``.
            priority_weight: read if present: importance weights ``[*B]``.
            steps_to_next_obs: read if present: the steps ``k >= 1`` from the observation to
                the ``"next"`` one of an n-step transition ``[*B]`` (as
                :class:`~maif.objectives.NStepReturns` and torchrl's ``MultiStep`` write it);
                the target bootstraps with ``gamma^k``. Absent means 1 (one-step TD).
        """

        preference: NestedKey = "preference"
        action: NestedKey = ("agents", "action")
        action_value: NestedKey = ("agents", "action_value")
        reward: NestedKey = ("agents", "reward")
        done: NestedKey = "done"
        terminated: NestedKey = "terminated"
        priority: NestedKey = "td_error"
        priority_weight: NestedKey = "priority_weight"
        steps_to_next_obs: NestedKey = "steps_to_next_obs"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    default_value_estimator = ValueEstimators.TD0
    _schedulable_buffers = frozenset({"zeta"})

    value_network: TensorDictModuleBase
    value_network_params: TensorDictParams
    target_value_network_params: TensorDictParams

    def __init__(
        self,
        value_network: TensorDictModuleBase,
        *,
        num_preferences: int = 8,
        preference_sampler: PreferenceSampler | None = None,
        include_own_preference: bool = True,
        double_q: bool = True,
        team_reduction: nn.Module | None = None,
        zeta: float = 0.0,
        reduction: str = "mean",
        use_prioritized_weights: str | bool = "auto",
        check_inputs: bool = True,
        value_max: Sequence[float | None] | None = None,
    ) -> None:
        if not isinstance(value_network, TensorDictModuleBase):
            raise ValueError(
                "value_network must be a tensordict module (e.g. make_mfq_value_network()), "
                f"got {type(value_network).__name__}"
            )
        if num_preferences < 0 or (num_preferences == 0 and not include_own_preference):
            raise ValueError(
                f"need at least one preference per transition, got num_preferences="
                f"{num_preferences} with include_own_preference={include_own_preference}"
            )
        if reduction not in ("mean", "sum", "none"):
            raise ValueError(f"reduction must be 'mean', 'sum' or 'none', got {reduction!r}")
        if not 0.0 <= zeta <= 1.0:
            raise ValueError(f"zeta must lie in [0, 1], got {zeta}")
        super().__init__()
        self.num_preferences = int(num_preferences)
        self.preference_sampler = preference_sampler or UniformSimplexSampler()
        self.include_own_preference = include_own_preference
        self.double_q = double_q
        self.team_reduction = team_reduction if team_reduction is not None else TeamSum()
        self.reduction = reduction
        self.use_prioritized_weights = use_prioritized_weights
        self.check_inputs = check_inputs
        self.register_buffer("zeta", torch.tensor(float(zeta)))
        self.register_buffer("value_max", _value_bounds(value_max), persistent=False)
        self._in_keys = None
        self.convert_to_functional(value_network, "value_network", create_target_params=True)

    # ----------------------------------------------------------------- keys / estimator
    def _forward_value_estimator_keys(self, **kwargs) -> None:
        # The estimator reads an internal team-level tensordict with fixed keys; only the
        # loss's own in_keys need refreshing.
        self._in_keys = None

    def _net_in_keys(self) -> list[NestedKey]:
        return list(self.value_network.in_keys)

    @property
    def in_keys(self) -> list[NestedKey]:
        if self._in_keys is None:
            k = self.tensor_keys
            keys = [k.action, k.preference, *self._net_in_keys()]
            keys += [("next", key) for key in self._net_in_keys() if key != k.preference]
            keys += [("next", k.reward), ("next", k.done), ("next", k.terminated)]
            self._in_keys = list(dict.fromkeys(keys))
        return self._in_keys

    @in_keys.setter
    def in_keys(self, value) -> None:  # LossModule's base may assign it
        self._in_keys = value

    @property
    def out_keys(self) -> list[str]:
        return ["loss_a", "loss_b", "l_a", "l_b", "zeta"]

    @out_keys.setter
    def out_keys(self, value) -> None:
        pass

    SUPPORTED_VALUE_ESTIMATORS = (ValueEstimators.TD0,)

    def make_value_estimator(self, value_type: ValueEstimators | None = None, **hyperparams):
        """Build the TD(0) estimator that carries ``gamma`` (``make_value_estimator(gamma=.99)``).

        The bootstrap is the envelope target computed by the loss; the estimator applies
        ``r + gamma^n (1 - terminated) * next_value`` (``n`` from ``steps_to_next_obs`` when a
        multi-step transform wrote it).
        """
        if value_type is None:
            value_type = self.default_value_estimator
        if isinstance(value_type, ValueEstimatorBase) or (
            isinstance(value_type, type) and issubclass(value_type, ValueEstimatorBase)
        ):
            return LossModule.make_value_estimator(self, value_type, **hyperparams)
        if value_type not in self.SUPPORTED_VALUE_ESTIMATORS:
            raise NotImplementedError(
                f"{type(self).__name__} supports the TD0 value estimator only, got {value_type}"
            )
        hp = dict(default_value_kwargs(value_type))
        hp.update(hyperparams)
        hp.pop("value_network", None)
        self._value_estimator = TD0Estimator(value_network=None, **hp)
        self.value_type = value_type
        return self

    @property
    def gamma(self) -> float:
        """The discount of the value estimator."""
        return float(self.value_estimator.gamma)

    # ----------------------------------------------------------------- network calls
    def _split_network(self) -> tuple[list[TensorDictModuleBase], list[TensorDictModuleBase]]:
        """(preference-free prefix, rest) of the value network's modules."""
        net = self.value_network
        pref = self.tensor_keys.preference
        if pref not in net.in_keys:
            raise ValueError(
                f"the value network does not read the preference key {pref!r} "
                f"(in_keys={net.in_keys}); the envelope operator needs a preference-conditioned Q"
            )
        if not isinstance(net, TensorDictSequential):
            return [], [net]
        modules = list(net.module)
        for i, m in enumerate(modules):
            if pref in m.in_keys:
                return modules[:i], modules[i:]
        return modules, []  # unreachable: pref is an in-key of the sequence

    def _action_values(
        self, td: TensorDictBase, preferences: torch.Tensor, params: TensorDictBase
    ) -> torch.Tensor:
        """Vector Q ``[N, P, M, A, K]`` of states ``td [N]`` under ``preferences [N, P, K]``."""
        prefix, suffix = self._split_network()
        N, P = preferences.shape[:2]
        with params.to_module(self.value_network):
            for m in prefix:
                td = m(td)
            fast = self._multi_preference_head(suffix)
            if fast is not None:
                state_key, mean_action_key = fast.in_keys[0], fast.in_keys[1]
                return fast.module.forward_preferences(
                    td.get(state_key), td.get(mean_action_key), preferences
                )
            tdp = td.unsqueeze(1).expand(N, P).clone(recurse=False)
            tdp.set(self.tensor_keys.preference, preferences)
            for m in suffix:
                tdp = m(tdp)
        q = tdp.get(self.tensor_keys.action_value, None)
        if q is None:
            raise KeyError(
                f"the value network did not write {self.tensor_keys.action_value!r}; "
                "use set_keys(action_value=...) to point the loss at its output"
            )
        return q

    def _multi_preference_head(self, suffix: list[TensorDictModuleBase]):
        """The suffix's single ``TensorDictModule`` if its net evaluates ``P`` preferences at once.

        It must read ``(state, mean_action, preference)`` and write the action values.
        """
        if len(suffix) != 1:
            return None
        m = suffix[0]
        net = getattr(m, "module", None)
        if not callable(getattr(net, "forward_preferences", None)):
            return None
        k = self.tensor_keys
        in_keys, out_keys = list(getattr(m, "in_keys", [])), list(getattr(m, "out_keys", []))
        if len(in_keys) != 3 or in_keys[2] != k.preference or out_keys != [k.action_value]:
            return None
        return m

    def _preferences(self, own: torch.Tensor) -> torch.Tensor:
        """The ``[N, P, K]`` training / candidate preferences of each transition."""
        N, K = own.shape
        parts = [own.unsqueeze(1)] if self.include_own_preference else []
        if self.num_preferences > 0:
            w = self.preference_sampler((N, self.num_preferences), own.device)
            if w.shape != (N, self.num_preferences, K):
                raise ValueError(
                    f"preference_sampler returned {tuple(w.shape)}, expected "
                    f"{(N, self.num_preferences, K)}"
                )
            parts.append(w.to(own.dtype))
        return torch.cat(parts, 1)

    def _check(self, flat: TensorDictBase, own: torch.Tensor, reward: torch.Tensor) -> None:
        k = self.tensor_keys
        if own.ndim != 2:
            raise ValueError(f"preference must be [*B, K], got {tuple(own.shape)}")
        if bool((own < -1e-4).any()) or bool(((own.sum(-1) - 1).abs() > 1e-4).any()):
            raise ValueError("preference must lie on the simplex (non-negative, summing to 1)")
        if reward.ndim != 3 or reward.shape[-1] != own.shape[-1]:
            raise ValueError(
                f"reward {k.reward!r} must be [*B, M, K={own.shape[-1]}], got {tuple(reward.shape)}"
            )
        action = flat.get(k.action)
        if action.shape[:-1] != reward.shape[:-1]:
            raise ValueError(
                f"action {tuple(action.shape)} and reward {tuple(reward.shape)} disagree on [*B, M]"
            )

    def _check_steps(self, steps: torch.Tensor, N: int) -> None:
        key = self.tensor_keys.steps_to_next_obs
        if steps.numel() != N or steps.is_floating_point() or steps.dtype == torch.bool:
            raise ValueError(
                f"{key!r} must hold one integer step count per transition ({N}), got "
                f"{steps.dtype} of shape {tuple(steps.shape)}"
            )
        if bool((steps < 1).any()):
            raise ValueError(f"{key!r} must be >= 1, got {steps.min().item()}")

    def _clip(self, q: torch.Tensor) -> torch.Tensor:
        if self.value_max is None:
            return q
        if self.value_max.shape[0] != q.shape[-1]:
            raise ValueError(
                f"value_max has {self.value_max.shape[0]} bounds but the network gives "
                f"{q.shape[-1]} objectives"
            )
        return torch.minimum(q, self.value_max.to(q.dtype))

    # ----------------------------------------------------------------- the loss
    @torch.no_grad()
    def envelope_target(
        self, next_td: TensorDictBase, preferences: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Envelope bootstrap ``[N, P, K]`` and the chosen candidate index ``[N, P]``.

        Args:
            next_td: next states ``[N]`` (value-network inputs, without the preference).
            preferences: ``[N, P, K]``; row ``p`` is the training preference, and all ``P`` rows
                are the candidates ``omega'``.
        """
        q_tgt = self._clip(
            self._action_values(next_td, preferences, self.target_value_network_params)
        )
        if self.double_q:
            q_sel = self._clip(
                self._action_values(next_td, preferences, self.value_network_params.data)
            )
        else:
            q_sel = q_tgt
        N, Q = preferences.shape[:2]
        P = Q
        # scal[n, p, q, m, a] = omega_p^T Q(s'^m, a, omega'_q)
        scal = torch.einsum("npk,nqmak->npqma", preferences, q_sel)
        a_star = scal.argmax(-1)  # [N, P, Q, M]
        shape = (N, P, *q_sel.shape[1:])
        team_sel = self.team_reduction(_gather_actions(q_sel.unsqueeze(1).expand(shape), a_star))
        score = (team_sel * preferences.unsqueeze(2)).sum(-1)  # [N, P, Q]
        q_star = score.argmax(-1)  # [N, P]
        team_tgt = self.team_reduction(_gather_actions(q_tgt.unsqueeze(1).expand(shape), a_star))
        idx = q_star[..., None, None].expand(N, P, 1, team_tgt.shape[-1])
        return team_tgt.gather(2, idx).squeeze(2), q_star

    def compute_td(self, tensordict: TensorDictBase) -> TensorDict:
        """Preferences, prediction and envelope target of a batch of transitions ``[*B]``.

        Returns:
            a tensordict ``[N]`` (``N = prod(B)``) with ``preferences [N, P, K]``,
            ``prediction [N, P, K]`` (``sum_j Q(s^j, a^j, abar^j, omega_p)``, with gradients),
            ``target [N, P, K]`` (the detached operator target) and ``choice [N, P]`` (the
            index of the envelope's ``omega*`` among the ``P`` candidates).
        """
        k = self.tensor_keys
        flat = tensordict.reshape(-1)
        own = flat.get(k.preference)
        reward = flat.get(("next", k.reward))
        if self.check_inputs:
            self._check(flat, own, reward)
        prefs = self._preferences(own)  # [N, P, K]
        N, P, K = prefs.shape

        net_keys = [key for key in self._net_in_keys() if key != k.preference]
        cur = flat.select(*net_keys)
        nxt = flat.get("next").select(*net_keys)

        # online prediction: Qhat[n, p] = sum_j Q(s^j, a^j, abar^j, omega_p)
        q = self._action_values(cur, prefs, self.value_network_params)  # [N, P, M, A, K]
        action = flat.get(k.action).to(q.dtype)  # [N, M, A]
        if action.shape[-1] != q.shape[-2]:
            raise ValueError(
                f"action has {action.shape[-1]} choices but the network gives {q.shape[-2]}"
            )
        pred = self.team_reduction((q * action[:, None, ..., None]).sum(-2))  # [N, P, K]

        bootstrap, choice = self.envelope_target(nxt, prefs)
        team_reward = reward.sum(-2).to(q.dtype)  # [N, K]
        terminated = flat.get(("next", k.terminated)).reshape(N, 1, -1)[..., :1]
        done = flat.get(("next", k.done), terminated).reshape(N, 1, -1)[..., :1]
        scratch = TensorDict(
            {
                "next": {
                    "reward": team_reward.unsqueeze(1).expand(N, P, K),
                    "terminated": terminated.expand(N, P, K),
                    "done": done.expand(N, P, K),
                }
            },
            [N, P],
        )
        steps = flat.get(k.steps_to_next_obs, None)
        if steps is not None:
            if self.check_inputs:
                self._check_steps(steps, N)
            scratch.set(
                self.value_estimator.tensor_keys.steps_to_next_obs,
                steps.reshape(N, 1, 1).expand(N, P, K).contiguous(),
            )
        with torch.no_grad():
            target = self.value_estimator.value_estimate(scratch, next_value=bootstrap)
        return TensorDict(
            preferences=prefs, prediction=pred, target=target, choice=choice, batch_size=[N]
        )

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """Compute the loss on a batch of transitions ``[*B]`` and write ``td_error``."""
        k = self.tensor_keys
        batch_shape = tensordict.batch_size
        terms = self.compute_td(tensordict)
        prefs, pred, target = terms["preferences"], terms["prediction"], terms["target"]
        N = prefs.shape[0]

        td_err = target - pred  # [N, P, K]
        l_a = td_err.pow(2).sum(-1)  # [N, P]
        l_b = (prefs * td_err).sum(-1).abs()  # [N, P]
        zeta = self.zeta
        per_a = (1 - zeta) * l_a.mean(-1)  # [N]
        per_b = zeta * l_b.mean(-1)

        with torch.no_grad():
            priority = (per_a + per_b).detach().reshape(batch_shape)
        tensordict.set(k.priority, priority)

        weights = None
        if self.use_prioritized_weights in (True, "auto"):
            w = tensordict.reshape(-1).get(k.priority_weight, None)
            if w is not None:
                weights = w.reshape(N).to(pred.dtype)
            elif self.use_prioritized_weights is True:
                raise KeyError(f"use_prioritized_weights=True but {k.priority_weight!r} is missing")
        loss_a = self._reduce_loss(per_a, weights=weights)
        loss_b = self._reduce_loss(per_b, weights=weights)
        if self.reduction == "none":
            loss_a, loss_b = loss_a.reshape(batch_shape), loss_b.reshape(batch_shape)
        out = TensorDict(
            loss_a=loss_a,
            loss_b=loss_b,
            l_a=l_a.mean().detach(),
            l_b=l_b.mean().detach(),
            zeta=zeta.detach().clone(),
        )
        self._clear_weakrefs(tensordict, out, "value_network_params", "target_value_network_params")
        return out
