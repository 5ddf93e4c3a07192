"""``DemonstrationMarginLoss``: DQfD's large-margin term on the scalarised team Q of demo rows.

For a demonstration row ``(s, a_E, omega)`` (a planner's joint action ``a_E`` in state ``s``,
labelled with the preference ``omega`` it is the demonstration for; DESIGN §2), the term of
Hester et al. (2018, eq. 3) applied to every agent of the team and summed like the TD target of
:class:`~maif.objectives.EnvelopeMeanFieldLoss`:

``J_E = sum_j [ max_a (omega^T Q^j(a) + l(a_E^j, a)) - omega^T Q^j(a_E^j) ]``,
``Q^j(a) = Q(s^j, a, abar^j, omega)``,

with ``l(a_E, a) = margin`` for ``a != a_E`` and ``0`` for ``a = a_E``. ``J_E >= 0``, and it is
zero exactly when every agent's demonstrated action beats each other action by at least the
margin under the row's own preference. Rows whose ``"demo"`` flag is False (collected
transitions) or that carry no ``"demo"`` entry contribute 0, as DQfD's ``lambda_2`` applies
to demonstration samples only.

Stalls (``stall=StallEscape(patience=K)``). A plan made with the execution-time stall escape
(``solver.escape=K``) shows how a stall ends: a seated agent next to a stuck one makes way. But
the escape draws from a hot Boltzmann policy, so most of its steps in a stall are waits, and the
plain margin then teaches the network to wait exactly where it should not. With ``stall``, the
term of every agent the escape's rule puts in a stall (:meth:`StallEscape.stalled`: off its goal
and still for ``K`` steps, or on its goal 4-adjacent to such an agent) counts only where its
demonstrated action is a move, with weight ``stall_weight``; a wait there counts 0. The rule is
read from the row itself: ``("agents", "still")`` (:class:`maif.envs.StillCounter`), on the goal
= no shortest-path direction at the agent's own cell (observation channels 2-5), neighbours from
``("agents", "relative_position")``.

Seated agents (``goal_margin``). The teachers' agents on their goals almost always wait, so the
plain margin makes every seated agent's wait beat its moves by ``margin``, a gap that TD alone
does not put there and that a seated agent must overcome to make way. ``goal_margin`` is the
margin of the agents on their goals (read as above), ``margin`` stays that of the others.

Composition. The loss is a separate :class:`~torchrl.objectives.LossModule` that takes the
*same* value network as the envelope loss: torchrl's functional conversion keeps the module's
own ``nn.Parameter`` objects, so both losses differentiate the same parameters and one
optimizer over ``envelope_loss.value_network_params`` trains both. It has no target network (the
margin term does not bootstrap). Sum the outputs the torchrl way::

    out = envelope(batch).update(margin(batch))
    total = sum(v for k, v in out.items() if k.startswith("loss_"))

Reduction. With ``reduction="mean"`` the per-row terms (zeros on collected rows) are averaged
over *all* rows of the batch, so the term's weight in the total follows the share of
demonstrations in the batch (the per-sample ``lambda_2`` of DQfD); ``"sum"`` sums them,
``"none"`` returns ``[*B]``.

Example:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> from maif.modules import make_mfq_value_network
    >>> net = make_mfq_value_network()
    >>> loss = DemonstrationMarginLoss(net, margin=0.8)
    >>> B, M = 3, 2
    >>> data = TensorDict({
    ...     "preference": torch.tensor([[0.5, 0.5]] * B),
    ...     "demo": torch.tensor([[True], [False], [True]]),
    ...     "agents": TensorDict({
    ...         "observation": torch.zeros(B, M, 6, 9, 9, dtype=torch.uint8),
    ...         "relative_position": torch.zeros(B, M, M, 4),
    ...         "mean_action": torch.zeros(B, M, 5),
    ...         "action": torch.nn.functional.one_hot(torch.zeros(B, M).long(), 5)}, [B, M]),
    ... }, [B])
    >>> out = loss(data)
    >>> sorted(out.keys())
    ['demo_accuracy', 'demo_fraction', 'loss_demo']
    >>> bool(out["loss_demo"] >= 0), round(float(out["demo_fraction"]), 4)
    (True, 0.6667)
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModuleBase, dispatch
from tensordict.utils import NestedKey
from torch import nn
from torchrl.objectives.common import LossModule

from maif.objectives.reduction import TeamSum
from maif.solvers.escape import StallEscape

__all__ = ["DemonstrationMarginLoss", "DEFAULT_MARGIN"]

#: DQfD's margin ``l(a_E, a)`` off the demonstrated action (Hester et al. 2018 use 0.8).
DEFAULT_MARGIN = 0.8


class DemonstrationMarginLoss(LossModule):
    """DQfD's supervised large-margin loss on the scalarised team Q of demonstration rows.

    Args:
        value_network: the tensordict module the envelope loss trains (writes vector
            Q-values ``[*B, M, A, K]`` at ``action_value`` from the agents' inputs and
            ``"preference"``); pass the same object to share its parameters.

    Keyword Args:
        margin: ``l(a_E, a)`` for ``a != a_E`` (>= 0; DQfD: 0.8).
        weight: ``lambda_2``, multiplies the term in ``loss_demo``.
        team_reduction: per-agent terms ``[..., M, 1]`` -> team ``[..., 1]``; use the envelope
            loss's reduction (default :class:`~maif.objectives.reduction.TeamSum`).
        reduction: ``"mean"`` (over all rows, non-demo rows count as 0), ``"sum"`` or
            ``"none"``.
        check_inputs: validate shapes, that the actions are one-hot and that preferences of
            demo rows lie on the simplex.
        stall: the stall escape's rule (its ``patience``): drop the waits of agents in a stall
            and weight their moves by ``stall_weight`` (module docstring); ``None``: off.
        stall_weight: the weight of a stalled agent's demonstrated move (``>= 0``).
        goal_margin: ``l(a_E, a)`` of the agents on their goals (``>= 0``; module docstring);
            ``None``: ``margin`` for every agent.

    The output holds ``loss_demo`` (``weight * J_E`` reduced), and, detached,
    ``demo_fraction`` (share of demo rows in the batch) and ``demo_accuracy`` (share of the
    demo rows' agent actions that are the network's greedy ``argmax_a omega^T Q``; NaN without
    demo rows).
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable tensordict keys (``set_keys(name=key)``).

        Attributes:
            preference: the row's preference ``[*B, K]``, an in-key of the value network (a
                demonstration's label: the preference its plan is the demonstration for).
            action: one-hot joint action ``[*B, M, A]`` (the demonstrated ``a_E``).
            action_value: where the value network writes vector Q-values ``[*B, M, A, K]``.
            demo: ``[*B, 1]`` (or ``[*B]``) bool; missing = no demonstration in the batch.
            observation, relative_position, still: read with ``stall`` only (the agents'
                ``[*B, M, 6, L, L]`` views, ``[*B, M, M, 4]`` messages, ``[*B, M, 1]`` counts);
                ``goal_margin`` reads ``observation``.
        """

        preference: NestedKey = "preference"
        action: NestedKey = ("agents", "action")
        action_value: NestedKey = ("agents", "action_value")
        demo: NestedKey = "demo"
        observation: NestedKey = ("agents", "observation")
        relative_position: NestedKey = ("agents", "relative_position")
        still: NestedKey = ("agents", "still")

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    default_value_estimator = None

    value_network: TensorDictModuleBase
    value_network_params: TensorDictParams
    target_value_network_params: TensorDictParams

    def __init__(
        self,
        value_network: TensorDictModuleBase,
        *,
        margin: float = DEFAULT_MARGIN,
        weight: float = 1.0,
        team_reduction: nn.Module | None = None,
        reduction: str = "mean",
        check_inputs: bool = True,
        stall: StallEscape | None = None,
        stall_weight: float = 1.0,
        goal_margin: float | None = None,
    ) -> None:
        if not isinstance(value_network, TensorDictModuleBase):
            raise ValueError(
                "value_network must be a tensordict module (e.g. make_mfq_value_network()), "
                f"got {type(value_network).__name__}"
            )
        if not margin >= 0:
            raise ValueError(f"margin must be >= 0, got {margin}")
        if not weight >= 0:
            raise ValueError(f"weight must be >= 0, got {weight}")
        if stall is not None and not isinstance(stall, StallEscape):
            raise TypeError(
                f"stall must be a maif.solvers.escape.StallEscape, got {type(stall).__name__}"
            )
        if not stall_weight >= 0:
            raise ValueError(f"stall_weight must be >= 0, got {stall_weight}")
        if goal_margin is not None and not goal_margin >= 0:
            raise ValueError(f"goal_margin must be >= 0, got {goal_margin}")
        if reduction not in ("mean", "sum", "none"):
            raise ValueError(f"reduction must be 'mean', 'sum' or 'none', got {reduction!r}")
        super().__init__()
        self.margin = float(margin)
        self.goal_margin = None if goal_margin is None else float(goal_margin)
        self.weight = float(weight)
        self.team_reduction = team_reduction if team_reduction is not None else TeamSum()
        self.reduction = reduction
        self.check_inputs = check_inputs
        self.stall = stall
        self.stall_weight = float(stall_weight)
        self._in_keys = None
        # no target network: the margin term does not bootstrap. The functional params are the
        # module's own Parameter objects, shared with any other loss built on the same network.
        self.convert_to_functional(value_network, "value_network", create_target_params=False)

    # ----------------------------------------------------------------- keys
    def _forward_value_estimator_keys(self, **kwargs) -> None:
        self._in_keys = None

    @property
    def in_keys(self) -> list[NestedKey]:
        if self._in_keys is None:
            k = self.tensor_keys
            keys = [k.action, k.preference, k.demo, *self.value_network.in_keys]
            self._in_keys = list(dict.fromkeys([*keys, *self._rule_keys()]))
        return self._in_keys

    def _rule_keys(self) -> list[NestedKey]:
        """The keys the stall rule and ``goal_margin`` read (beyond the network's)."""
        k = self.tensor_keys
        keys = [k.observation, k.relative_position, k.still] if self.stall is not None else []
        if self.goal_margin is not None and k.observation not in keys:
            keys.append(k.observation)
        return keys

    @in_keys.setter
    def in_keys(self, value) -> None:  # LossModule's base may assign it
        self._in_keys = value

    @property
    def out_keys(self) -> list[str]:
        return ["loss_demo", "demo_fraction", "demo_accuracy"]

    @out_keys.setter
    def out_keys(self, value) -> None:
        pass

    def make_value_estimator(self, value_type=None, **hyperparams):
        """The margin term has no value estimator (it does not bootstrap); a no-op."""
        return self

    # ----------------------------------------------------------------- the loss
    def _demo_mask(self, flat: TensorDictBase) -> torch.Tensor:
        key = self.tensor_keys.demo
        demo = flat.get(key, None)
        N = flat.shape[0]
        if demo is None:
            return torch.zeros(N, dtype=torch.bool, device=flat.device)
        if demo.dtype != torch.bool:
            raise ValueError(f"{key!r} must be bool, got {demo.dtype}")
        if demo.numel() != N:
            raise ValueError(
                f"{key!r} must be [*B, 1] or [*B], got {tuple(demo.shape)} for {N} rows"
            )
        return demo.reshape(N)

    def _check(self, rows: TensorDictBase, q: torch.Tensor) -> None:
        k = self.tensor_keys
        action = rows.get(k.action)
        pref = rows.get(k.preference)
        if action.shape != q.shape[:-1]:
            raise ValueError(
                f"action {k.action!r} must be one-hot [*B, M, A={q.shape[-2]}] matching the "
                f"network's Q-values {tuple(q.shape)}, got {tuple(action.shape)}"
            )
        bad = action.to(torch.int64).sum(-1) != 1
        if bool(bad.any()):
            n, j = bad.nonzero()[0].tolist()
            raise ValueError(f"demo action of agent {j} in demo row {n} is not one-hot")
        if pref.shape != (q.shape[0], q.shape[-1]):
            raise ValueError(
                f"preference {k.preference!r} must be [*B, K={q.shape[-1]}], "
                f"got {tuple(pref.shape)}"
            )
        if bool((pref < -1e-4).any()) or bool(((pref.sum(-1) - 1).abs() > 1e-4).any()):
            raise ValueError("preference of a demo row must lie on the simplex")

    def margin_terms(self, tensordict: TensorDictBase) -> TensorDict:
        """Per-row ``J_E`` of a batch ``[*B]`` (0 on non-demo rows) and the greedy hits.

        Returns:
            a tensordict ``[N]`` (``N = prod(B)``) with ``j_e [N]`` (with gradients),
            ``demo [N]`` bool and ``correct [N, M]`` bool (greedy action = ``a_E``; False on
            non-demo rows).
        """
        k = self.tensor_keys
        flat = tensordict.reshape(-1)
        N = flat.shape[0]
        mask = self._demo_mask(flat)
        net = self.value_network
        if k.preference not in net.in_keys:
            raise ValueError(
                f"the value network does not read the preference key {k.preference!r} "
                f"(in_keys={net.in_keys}); the margin is on omega^T Q(s, a, omega)"
            )
        j_e = torch.zeros(N, device=flat.device)
        M = flat.get(k.action).shape[-2]
        correct = torch.zeros(N, M, dtype=torch.bool, device=flat.device)
        if bool(mask.any()):
            rule_keys = self._rule_keys()
            missing = [key for key in rule_keys if key not in flat.keys(True)]
            if missing:
                raise KeyError(
                    f"the margin loss's stall rule or goal_margin reads {missing[0]!r}, which "
                    "the batch lacks (the still counts come from maif.envs.StillCounter: train "
                    "with model.still_steps and demonstrations written with it)"
                )
            rows = flat[mask].select(k.action, *dict.fromkeys([*net.in_keys, *rule_keys]))
            with self.value_network_params.to_module(net):
                out = net(rows.exclude(k.action).clone(recurse=False))
            q = out.get(k.action_value, None)
            if q is None:
                raise KeyError(
                    f"the value network did not write {k.action_value!r}; "
                    "use set_keys(action_value=...) to point the loss at its output"
                )
            if self.check_inputs:
                self._check(rows, q)
            omega = rows.get(k.preference).to(q.dtype)  # [n, K]
            scal = torch.einsum("nk,nmak->nma", omega, q)  # omega^T Q(s^j, a, omega)
            expert = rows.get(k.action).to(q.dtype)  # [n, M, A] one-hot a_E
            q_expert = (scal * expert).sum(-1)  # [n, M]
            augmented = scal + self.margins(rows).to(q.dtype)[..., None] * (1.0 - expert)
            per_agent = augmented.amax(-1) - q_expert  # [n, M], >= 0
            if self.stall is not None:
                per_agent = per_agent * self.stall_weights(rows).to(per_agent.dtype)
            team = self.team_reduction(per_agent.unsqueeze(-1)).squeeze(-1)  # [n]
            j_e = j_e.to(team.dtype).masked_scatter(mask, team)
            with torch.no_grad():
                hit = scal.argmax(-1) == expert.argmax(-1)
                correct = correct.masked_scatter(mask[:, None].expand(N, M), hit)
        return TensorDict(j_e=j_e, demo=mask, correct=correct, batch_size=[N])

    def margins(self, rows: TensorDictBase) -> torch.Tensor:
        """``[n, M]`` margins ``l(a_E, a)`` of the agents of rows ``[n]``: ``goal_margin`` for
        the agents on their goals, ``margin`` for the others."""
        action = rows.get(self.tensor_keys.action)
        margins = torch.full(action.shape[:-1], self.margin, device=action.device)
        if self.goal_margin is not None:
            margins[self.on_goal(rows)] = self.goal_margin
        return margins

    def on_goal(self, rows: TensorDictBase) -> torch.Tensor:
        """``[n, M]``: the agents with no shortest-path direction at their own cell (no move
        lowers their distance), read from observation channels 2-5."""
        obs = rows.get(self.tensor_keys.observation)
        c = obs.shape[-1] // 2
        return obs[..., 2:6, c, c].sum(-1) == 0

    def stall_view(self, rows: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """What the stall rule reads from rows ``[n]``: ``on_goal [n, M]`` (no move lowers the
        distance), ``adjacent [n, M, M]`` (4-neighbours) and ``still [n, M]``, the arguments of
        :meth:`StallEscape.stalled`."""
        k = self.tensor_keys
        adjacent = rows.get(k.relative_position)[..., :2].abs().sum(-1) == 1
        return self.on_goal(rows), adjacent, rows.get(k.still).squeeze(-1)

    def stall_weights(self, rows: TensorDictBase) -> torch.Tensor:
        """``[n, M]`` weights of the agents' margin terms under ``stall`` (module docstring):
        0 for a wait in a stall, ``stall_weight`` for a move in a stall, 1 elsewhere."""
        hot = self.stall.stalled(*self.stall_view(rows))
        waits = rows.get(self.tensor_keys.action)[..., -1].bool()  # the wait is the last action
        weights = torch.ones(hot.shape, device=hot.device)
        weights[hot & ~waits] = self.stall_weight
        weights[hot & waits] = 0.0
        return weights

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """``loss_demo`` of a batch of rows ``[*B]`` (demo and collected rows mixed)."""
        terms = self.margin_terms(tensordict)
        j_e, mask, correct = terms["j_e"], terms["demo"], terms["correct"]
        loss = self.weight * j_e
        if self.reduction == "mean":
            loss = loss.mean()
        elif self.reduction == "sum":
            loss = loss.sum()
        else:
            loss = loss.reshape(tensordict.batch_size)
        n_demo = int(mask.sum())
        nan = torch.tensor(float("nan"), device=j_e.device)
        accuracy = correct[mask].float().mean() if n_demo else nan
        out = TensorDict(
            loss_demo=loss,
            demo_fraction=mask.float().mean().detach(),
            demo_accuracy=accuracy.detach(),
        )
        self._clear_weakrefs(tensordict, out, "value_network_params")
        return out
