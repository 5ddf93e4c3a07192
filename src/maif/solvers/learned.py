"""The learned MFC-EQ solver: the policy of a checkpoint rolled out over a whole instance set.

``maif evaluate solver=mfceq solver.checkpoint=PATH solver.preference=0.5`` goes through
:class:`MFCEQSolver`, a :class:`~maif.solvers.protocol.SetSolver`: it plans a whole instance
set at once (``solve_set``), stepping all instances together in one ``MAiFEnv`` batch
(:func:`maif.solvers.rollout.policy_rollout`), so the runtime reported per instance is the
batch wall time divided by the batch size. :func:`load_policy_network` rebuilds the network of
a ``maif train`` checkpoint; without one, the model shipped with maif
(:data:`PACKAGED_CHECKPOINT`) is used. ``solver.shield=pibt`` executes the policy through the
CS-PIBT collision shield (:mod:`maif.solvers.shield`), ``solver.escape=3`` with the stall
escape (:mod:`maif.solvers.escape`); the default is the pure policy.

Example:
    >>> from maif.envs import InstanceGenerator
    >>> from maif.solvers.learned import MFCEQSolver
    >>> solver = MFCEQSolver(preference=0.5, max_steps=16)  # the shipped model
    >>> plans = solver.solve_set(InstanceGenerator(12, 3, 3, seed=0).sample(2))
    >>> len(plans), solver.fov, all(p.status in ("solved", "failed") for p in plans)
    (2, 9, True)
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase

from maif.solvers.escape import make_escape
from maif.solvers.protocol import Plan
from maif.solvers.rollout import policy_rollout
from maif.solvers.shield import check_shield

__all__ = ["PACKAGED_CHECKPOINT", "MFCEQSolver", "load_policy_network"]

logger = logging.getLogger(__name__)

#: The model shipped inside the package (issue 6); used when no checkpoint is given.
PACKAGED_CHECKPOINT = Path(__file__).resolve().parent.parent / "checkpoints" / "mfceq.pt"


def load_policy_network(checkpoint: str | Path, device: str = "cpu"):
    """The value network of a ``maif train`` checkpoint, and its field of view.

    Raises:
        ValueError: the file is missing, unreadable, unsafe, not a maif checkpoint, lacks the
            network's config (``config.model``, ``config.env.fov``), or holds weights of
            another architecture than that config (one paragraph naming the first mismatches).

    Example:
        >>> net, fov = load_policy_network(PACKAGED_CHECKPOINT)
        >>> fov, net.training
        (9, False)
    """
    from dataclasses import fields

    from maif.trainers.builders import make_value_network
    from maif.trainers.checkpoint import check_state_dict, read_checkpoint
    from maif.trainers.config import ModelConfig

    state = read_checkpoint(checkpoint)
    accepted = (
        "Accepted: a checkpoint written by maif train, which holds config.model, "
        "config.env.fov and the matching policy_network weights."
    )
    config = state["config"] if isinstance(state["config"], dict) else {}
    model_cfg = config.get("model")
    fov = (config.get("env") or {}).get("fov") if isinstance(config.get("env"), dict) else None
    lacking = [k for k, v in (("config.model", model_cfg), ("config.env.fov", fov)) if v is None]
    if "policy_network" not in state:
        lacking.append("policy_network")
    if lacking:
        raise ValueError(
            f"checkpoint {str(checkpoint)!r} lacks {', '.join(lacking)}, so the network cannot "
            f"be rebuilt. {accepted}"
        )
    known = {f.name for f in fields(ModelConfig)}
    unknown = sorted(set(model_cfg) - known) if isinstance(model_cfg, dict) else None
    if unknown is None or unknown:
        raise ValueError(
            f"checkpoint {str(checkpoint)!r}: config.model holds "
            f"{unknown if unknown else type(model_cfg).__name__}, not fields of ModelConfig "
            f"({sorted(known)}). {accepted}"
        )
    net = make_value_network(ModelConfig(**model_cfg), int(fov))
    check_state_dict(
        net.state_dict(),
        state["policy_network"],
        f"checkpoint {str(checkpoint)!r}: policy_network",
        f"Its config.model builds the expected shapes; {accepted[0].lower()}{accepted[1:]}",
    )
    net.load_state_dict(state["policy_network"])
    return net.to(device).eval(), int(fov)


def _preferences_for(checkpoint: str, mix_lambda: float) -> tuple[dict, dict]:
    """For ``MIX(mix_lambda)``: ``{layout: (network preference, rule)}``, with the general
    choice under ``None`` (each layout's own table, else the general one, else the analytic
    map), and ``{setting: (network preference, rule)}`` of the per-setting tables.
    """
    from maif.trainers.calibration import (
        CALIBRATION_LAYOUTS,
        SETTING_TABLES_KEY,
        analytic_network_preference,
        calibration_of,
    )
    from maif.trainers.checkpoint import read_checkpoint

    state = read_checkpoint(checkpoint)
    general = calibration_of(state)
    layouts = {}
    for layout in (None, *CALIBRATION_LAYOUTS):
        table = calibration_of(state, layout)
        if table is None:
            layouts[layout] = (analytic_network_preference(mix_lambda), "analytic")
        else:
            own = layout is not None and table != general
            rule = f"calibrated for the {layout} layout" if own else "calibrated"
            layouts[layout] = (table.network_preference(mix_lambda), rule)
    settings = {
        key: (
            calibration_of(state, setting=key).network_preference(mix_lambda),
            f"calibrated for {key}",
        )
        for key in sorted(state.get(SETTING_TABLES_KEY) or {})
    }
    return layouts, settings


class MFCEQSolver:
    """``solver=mfceq``: the MFC-EQ policy of a checkpoint at a fixed preference.

    Args:
        checkpoint: a ``maif train`` checkpoint (default: the model shipped with maif).
        preference: the raw network input ``lam`` of ``omega = (lam, 1 - lam)``, in ``[0, 1]``
            (default 0.5 unless ``mix_lambda`` is given).
        mix_lambda: instead of ``preference``, the trade-off ``MIX(mix_lambda)`` to minimise:
            the network preference is then picked by the checkpoint's calibration table, or
            by the analytic map when it has none (:mod:`maif.trainers.calibration`); the
            general choice is logged and kept as ``preference`` / ``preference_rule``. Where
            the checkpoint carries a table for a start layout (``maif calibrate layout=...``),
            each instance of that layout runs at its table's choice instead
            (:meth:`network_preferences`; ``layout_preferences`` holds them), and each
            instance of a setting with a table of its own (``maif calibrate setting=true``) at
            that table's (``setting_preferences``).
        beta: the paper's Boltzmann policy ``softmax(beta * omega^T Q)`` (default 50: greedy
            but for near-ties, which it breaks at random, seeded); ``None`` for the greedy
            policy.
        seed: seed of the Boltzmann sampling.
        max_steps: step limit per episode (256).
        batch_size: instances stepped together.
        device: where to run.
        time_limit_s: accepted for symmetry with the planners; the rollout is bounded by
            ``max_steps`` instead.
        shield: ``None`` (default: the pure policy) or ``"pibt"``: every joint action goes
            through the CS-PIBT execution-time collision shield
            (:func:`maif.solvers.shield.cs_pibt`; the policy's action is each agent's first
            choice), so no agent ever collides. A separate solver row, never the pure
            policy's.
        escape: ``None`` (default: off) or the patience ``K >= 1`` of the stall escape
            (:class:`maif.solvers.escape.StallEscape`): an agent off its goal that has not
            moved for ``K`` steps, and each agent on its goal 4-adjacent to it, samples its
            action at the inverse temperature ``escape_beta``. A separate solver row too.
        escape_beta: the escape's inverse temperature (default 2; only with ``escape``).
    """

    parallel = False

    def __init__(
        self,
        checkpoint: str | None = None,
        preference: float | None = None,
        mix_lambda: float | None = None,
        beta: float | None = 50.0,
        seed: int = 0,
        max_steps: int = 256,
        batch_size: int = 256,
        device: str = "cpu",
        time_limit_s: float | None = None,
        shield: str | None = None,
        escape: int | None = None,
        escape_beta: float = 2.0,
    ) -> None:
        if preference is not None and mix_lambda is not None:
            raise ValueError(
                "give solver.preference (the raw network input) or solver.mix_lambda (the MIX "
                f"trade-off to minimise), not both (got {preference} and {mix_lambda})"
            )
        preference = 0.5 if preference is None else float(preference)
        if not 0.0 <= preference <= 1.0:
            raise ValueError(f"solver.preference must lie in [0, 1], got {preference}")
        if checkpoint is None:
            if not PACKAGED_CHECKPOINT.exists():
                raise ValueError(
                    "no solver.checkpoint given and no model is shipped with this install "
                    f"({PACKAGED_CHECKPOINT} is missing)"
                )
            checkpoint = PACKAGED_CHECKPOINT
        self.checkpoint = str(checkpoint)
        self.preference = preference
        if beta is not None and not float(beta) > 0:
            raise ValueError(f"solver.beta must be > 0 (or null for greedy), got {beta}")
        self.beta = None if beta is None else float(beta)
        self.seed = int(seed)
        self.shield = check_shield(shield, "solver.shield")
        self.escape = make_escape(escape, escape_beta, "solver.escape")
        self.max_steps = int(max_steps)
        self.batch_size = int(batch_size)
        self.device = device
        self.network, self.fov = load_policy_network(self.checkpoint, device)
        self.mix_lambda = None if mix_lambda is None else float(mix_lambda)
        self.preference_rule = "given"
        #: ``{start layout: (network preference, rule)}`` (maif.trainers.calibration)
        self.layout_preferences: dict[str, tuple[float, str]] = {}
        #: ``{"HxW/M/layout": (network preference, rule)}`` (maif.trainers.calibration)
        self.setting_preferences: dict[str, tuple[float, str]] = {}
        if self.mix_lambda is not None:
            chosen, self.setting_preferences = _preferences_for(self.checkpoint, self.mix_lambda)
            self.preference, self.preference_rule = chosen.pop(None)
            self.layout_preferences = chosen
            logger.info(
                "solver.mix_lambda=%g -> network preference %g (%s rule)%s",
                self.mix_lambda,
                self.preference,
                self.preference_rule,
                "".join(
                    f"; {layout} instances: {lam:g} ({rule} rule)"
                    for layout, (lam, rule) in chosen.items()
                    if rule != self.preference_rule
                )
                + "".join(
                    f"; {key} instances: {lam:g}"
                    for key, (lam, _) in self.setting_preferences.items()
                ),
            )

    def network_preferences(self, instances: TensorDictBase) -> list[float]:
        """The network preference each instance of a set runs at: its setting's
        (``setting_preferences``), else its start layout's (``layout_preferences``), else
        ``preference``.

        Example:
            >>> from maif.envs import InstanceGenerator
            >>> MFCEQSolver(preference=0.8).network_preferences(
            ...     InstanceGenerator(12, 3, 3, seed=0).sample(2))
            [0.8, 0.8]
        """
        tables = [*self.layout_preferences.values(), *self.setting_preferences.values()]
        if {lam for lam, _ in tables} <= {self.preference}:  # none that differs
            return [self.preference] * instances.shape[0]
        from maif.trainers.calibration import instance_settings, setting_layout

        # a setting's own table, else its layout's
        return [
            self.setting_preferences.get(key, self.layout_preferences[setting_layout(key)])[0]
            for key in instance_settings(instances)
        ]

    def solve_set(self, instances: TensorDictBase) -> list[Plan]:
        """One :class:`~maif.solvers.protocol.Plan` per instance (``"failed"`` where the
        agents are not all on their goals after ``max_steps``); the instances of each network
        preference (:meth:`network_preferences`) are rolled out together."""
        lams = self.network_preferences(instances)
        plans: list[Plan | None] = [None] * instances.shape[0]
        for lam in sorted(set(lams)):
            index = [i for i, value in enumerate(lams) if value == lam]
            group = instances if len(index) == len(lams) else instances[torch.tensor(index)]
            for i, plan in zip(index, self._solve_at(group, lam), strict=True):
                plans[i] = plan
        return plans

    def _solve_at(self, instances: TensorDictBase, lam: float) -> list[Plan]:
        out = policy_rollout(
            self.network,
            instances,
            lam=lam,
            max_steps=self.max_steps,
            fov=self.fov,
            batch_size=self.batch_size,
            device=self.device,
            beta=self.beta,
            seed=self.seed,
            shield=self.shield,
            escape=self.escape,
        )
        plans = []
        for i in range(instances.shape[0]):
            ok = bool(out["success"][i])
            T = int(out["makespan"][i]) if ok else out["paths"].shape[2] - 1
            paths = out["paths"][i, :, : T + 1].numpy().astype(np.int64)
            plans.append(
                Plan(
                    paths if ok else None,
                    status="solved" if ok else "failed",
                    runtime_s=float(out["runtime_s"][i]),
                    message="" if ok else f"not all agents on their goals after {T} steps",
                )
            )
        return plans
