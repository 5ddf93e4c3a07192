"""The learned MFC-EQ solver: a greedy, batched rollout of the policy over an instance set.

``maif evaluate solver=mfceq solver.checkpoint=PATH solver.preference=0.5`` goes through
:class:`MFCEQSolver`, which plans a whole instance set at once (``solve_set``): all instances
are stepped together in one ``MAiFEnv`` batch, so the runtime reported per instance is the
batch wall time divided by the batch size.

Example:
    >>> from maif.envs import InstanceGenerator
    >>> from maif.trainers.builders import make_value_network
    >>> from maif.trainers.config import ModelConfig
    >>> from maif.trainers.solver import greedy_rollout
    >>> insts = InstanceGenerator(12, 3, 3, seed=0).sample(2)
    >>> out = greedy_rollout(make_value_network(ModelConfig()), insts, max_steps=4)
    >>> out["paths"].shape
    torch.Size([2, 3, 5, 2])
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs import ExplorationType, TransformedEnv, set_exploration_type
from torchrl.envs.utils import step_mdp

from maif.envs import MAiFEnv, PreferenceTransform
from maif.modules import make_mfq_policy

__all__ = ["MFCEQSolver", "greedy_rollout", "load_policy_network"]

logger = logging.getLogger(__name__)

#: The model shipped inside the package (issue 6); used when no checkpoint is given.
PACKAGED_CHECKPOINT = Path(__file__).resolve().parent.parent / "checkpoints" / "mfceq.pt"


@torch.no_grad()
def greedy_rollout(
    value_network,
    instances: TensorDictBase,
    lam: float = 0.5,
    max_steps: int = 256,
    fov: int = 9,
    batch_size: int = 256,
    device: str | torch.device = "cpu",
    beta: float | None = None,
    seed: int = 0,
) -> dict[str, torch.Tensor]:
    """Roll the policy out on every instance of a set: greedy ``argmax_a omega^T Q``, or the
    paper's Boltzmann policy ``a ~ softmax(beta * omega^T Q)`` per agent when ``beta`` is given.

    Args:
        value_network: writes ``("agents", "action_value")`` (e.g. from
            :func:`maif.trainers.builders.make_value_network` or a checkpoint).
        instances: an instance set ``[N]`` (DESIGN §2); the dynamic switch is honoured.
        lam: the preference ``omega = (lam, 1 - lam)``.
        max_steps: step limit (failure past it).
        fov: the field of view the network was trained with.
        batch_size: instances stepped together.
        device: where to run.
        beta: inverse temperature of the Boltzmann policy (``None``: greedy). A large ``beta``
            (e.g. 50) is greedy but for near-ties, which breaks the symmetric waits ("after
            you") that can stall a deterministic decentralised team.
        seed: seeds the Boltzmann sampling (the same seed gives the same paths).

    Returns:
        ``{"paths" [N, M, T+1, 2], "success" [N], "makespan" [N] (-1 on failure),
        "runtime_s" [N]}``; an episode's path repeats its last cell after it ended.
    """
    if beta is None:
        policy = make_mfq_policy(value_network, exploration="greedy")
    elif not beta > 0:
        raise ValueError(f"beta must be > 0 (or None for the greedy policy), got {beta}")
    else:
        policy = make_mfq_policy(value_network, exploration="boltzmann", beta_init=float(beta))
    policy = policy.to(device)
    N = instances.shape[0]
    chunks = []
    for lo in range(0, N, batch_size):
        chunk = instances[lo : lo + batch_size]
        env = TransformedEnv(
            MAiFEnv(
                instances=chunk,
                batch_size=[chunk.shape[0]],
                fov=fov,
                max_steps=max_steps,
                device=device,
            ),
            PreferenceTransform(lam=lam),
        )
        with torch.random.fork_rng(devices=[]):  # seeded sampling, the caller's RNG untouched
            torch.manual_seed(seed + lo)
            chunks.append(_rollout(env, policy, max_steps, stochastic=beta is not None))
    T = max(c["paths"].shape[2] for c in chunks)
    paths = torch.cat(
        [
            torch.cat(
                [c["paths"], c["paths"][:, :, -1:].expand(-1, -1, T - c["paths"].shape[2], -1)], 2
            )
            for c in chunks
        ]
    )
    return {
        "paths": paths,
        "success": torch.cat([c["success"] for c in chunks]),
        "makespan": torch.cat([c["makespan"] for c in chunks]),
        "runtime_s": torch.cat([c["runtime_s"] for c in chunks]),
    }


def _rollout(env, policy, max_steps: int, stochastic: bool) -> dict[str, torch.Tensor]:
    start = time.perf_counter()
    mode = ExplorationType.RANDOM if stochastic else ExplorationType.DETERMINISTIC
    with set_exploration_type(mode):
        td = env.reset()
        n = td.shape[0]
        positions = [td["agents", "position"].cpu()]
        finished = torch.zeros(n, dtype=torch.bool)
        makespan = torch.full((n,), -1, dtype=torch.int64)
        for t in range(1, max_steps + 1):
            if bool(finished.any()):  # finished envs sit out (the env refuses to step them)
                td.set("_step", ~finished[:, None].to(td.device))
            td = env.step(policy(td))
            nxt = td["next"]
            pos = nxt["agents", "position"].cpu()
            positions.append(torch.where(finished[:, None, None], positions[-1], pos))
            done = nxt["done"].reshape(-1).cpu() & ~finished
            term = nxt["terminated"].reshape(-1).cpu() & done
            makespan[term] = t
            finished |= done
            if bool(finished.all()):
                break
            td = step_mdp(td)
    wall = time.perf_counter() - start
    return {
        "paths": torch.stack(positions, dim=2),
        "success": makespan >= 0,
        "makespan": makespan,
        "runtime_s": torch.full((n,), wall / n, dtype=torch.float64),
    }


def load_policy_network(checkpoint: str | Path, device: str = "cpu"):
    """The value network of a ``maif train`` checkpoint, and its field of view.

    Raises:
        ValueError: the file is missing, unreadable, unsafe, not a maif checkpoint, lacks the
            network's config (``config.model``, ``config.env.fov``), or holds weights of
            another architecture than that config (one paragraph naming the first mismatches).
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


def _preference_for(checkpoint: str, mix_lambda: float) -> tuple[float, str]:
    """The network preference for ``MIX(mix_lambda)`` and the rule that chose it."""
    from maif.trainers.calibration import analytic_network_preference, calibration_of
    from maif.trainers.checkpoint import read_checkpoint

    table = calibration_of(read_checkpoint(checkpoint))
    if table is None:
        return analytic_network_preference(mix_lambda), "analytic"
    return table.network_preference(mix_lambda), "calibrated"


class MFCEQSolver:
    """``solver=mfceq``: the MFC-EQ policy of a checkpoint at a fixed preference.

    Args:
        checkpoint: a ``maif train`` checkpoint (default: the model shipped with maif).
        preference: the raw network input ``lam`` of ``omega = (lam, 1 - lam)``, in ``[0, 1]``
            (default 0.5 unless ``mix_lambda`` is given).
        mix_lambda: instead of ``preference``, the trade-off ``MIX(mix_lambda)`` to minimise:
            the network preference is then picked by the checkpoint's calibration table, or
            by the analytic map when it has none (:mod:`maif.trainers.calibration`); the
            choice is logged and kept as ``preference`` / ``preference_rule``.
        beta: the paper's Boltzmann policy ``softmax(beta * omega^T Q)`` (default 50: greedy
            but for near-ties, which it breaks at random, seeded); ``None`` for the greedy
            policy.
        seed: seed of the Boltzmann sampling.
        max_steps: step limit per episode (256).
        batch_size: instances stepped together.
        device: where to run.
        time_limit_s: accepted for symmetry with the planners; the rollout is bounded by
            ``max_steps`` instead.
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
        self.max_steps = int(max_steps)
        self.batch_size = int(batch_size)
        self.device = device
        self.network, self.fov = load_policy_network(self.checkpoint, device)
        self.mix_lambda = None if mix_lambda is None else float(mix_lambda)
        self.preference_rule = "given"
        if self.mix_lambda is not None:
            self.preference, self.preference_rule = _preference_for(
                self.checkpoint, self.mix_lambda
            )
            logger.info(
                "solver.mix_lambda=%g -> network preference %g (%s rule)",
                self.mix_lambda,
                self.preference,
                self.preference_rule,
            )

    def solve_set(self, instances: TensorDictBase) -> list:
        from maif.planners.common import Plan

        out = greedy_rollout(
            self.network,
            instances,
            lam=self.preference,
            max_steps=self.max_steps,
            fov=self.fov,
            batch_size=self.batch_size,
            device=self.device,
            beta=self.beta,
            seed=self.seed,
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
