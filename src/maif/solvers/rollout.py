"""Roll a preference-conditioned Q-network out on an instance set, all instances batched.

:func:`policy_rollout` steps every instance of a set together in one ``MAiFEnv`` batch with the
greedy policy ``argmax_a omega^T Q`` or, given ``beta``, the paper's Boltzmann policy
``a ~ softmax(beta * omega^T Q)``, and returns the joint paths with success and makespan. It
is what the learned solver (:class:`maif.solvers.learned.MFCEQSolver`), the trainer's greedy
evaluations and the preference calibration run. :func:`greedy_rollout` is the same function
under its older name (it ran the greedy policy only when it was named). With
``shield="pibt"`` every joint action goes through the CS-PIBT collision shield of
:mod:`maif.solvers.shield` before the env steps (no agent collides; the policy's own action is
each agent's first choice); the default ``shield=None`` runs the pure policy. With
``escape=StallEscape(...)`` (:mod:`maif.solvers.escape`) the agents of a stall sample their
actions at a low inverse temperature (before the shield, where both are on). The rollout's env
writes every agent's stall counter (:class:`maif.envs.StillCounter`), which the escape and a
network with the stall input (``model.still_steps > 0``) read.

Example:
    >>> from maif.envs import InstanceGenerator
    >>> from maif.trainers.builders import make_value_network
    >>> from maif.trainers.config import ModelConfig
    >>> from maif.solvers.rollout import policy_rollout
    >>> insts = InstanceGenerator(12, 3, 3, seed=0).sample(2)
    >>> out = policy_rollout(make_value_network(ModelConfig()), insts, max_steps=4)
    >>> out["paths"].shape
    torch.Size([2, 3, 5, 2])
"""

from __future__ import annotations

import time

import torch
from tensordict import TensorDictBase
from torchrl.envs import Compose, ExplorationType, TransformedEnv, set_exploration_type
from torchrl.envs.utils import step_mdp

from maif.envs import MAiFEnv, PreferenceTransform, StillCounter
from maif.envs.dynamics import ACTION_DELTAS, WAIT
from maif.modules import make_mfq_policy
from maif.modules.keys import ACTION_KEY, SCALAR_VALUE_KEY, STILL_KEY
from maif.solvers.escape import StallEscape
from maif.solvers.shield import check_shield, cs_pibt, update_priorities

__all__ = ["greedy_rollout", "policy_rollout"]


@torch.no_grad()
def policy_rollout(
    value_network,
    instances: TensorDictBase,
    lam: float = 0.5,
    max_steps: int = 256,
    fov: int = 9,
    batch_size: int = 256,
    device: str | torch.device = "cpu",
    beta: float | None = None,
    seed: int = 0,
    shield: str | None = None,
    escape: StallEscape | None = None,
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
        shield: ``None`` (the pure policy) or ``"pibt"``: the CS-PIBT execution-time collision
            shield (:func:`maif.solvers.shield.cs_pibt`): each step, the policy's action is
            every agent's first choice, its other actions follow by ``omega^T Q``, and PIBT
            (priorities from :func:`~maif.solvers.shield.update_priorities`, reset at every
            episode start) turns them into a joint action that collides nobody.
        escape: ``None`` (the pure policy) or a :class:`~maif.solvers.escape.StallEscape`:
            each step, the agents it names (stuck off their goals for ``patience`` steps, and
            their seated neighbours) draw their actions from ``softmax(escape.beta *
            omega^T Q)`` (from the seeded generator) instead of the policy's.

    Returns:
        ``{"paths" [N, M, T+1, 2], "success" [N], "makespan" [N] (-1 on failure),
        "runtime_s" [N], "collisions" [N]}``; an episode's path repeats its last cell after it
        ended; ``collisions`` counts the agent-steps the env reverted (a move off the map, into
        an obstacle, a swap or a contested cell: DESIGN §1), 0 with the shield.
    """
    check_shield(shield)
    if escape is not None and not isinstance(escape, StallEscape):
        raise TypeError(
            f"escape must be a maif.solvers.escape.StallEscape or None, got {type(escape).__name__}"
        )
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
            Compose(PreferenceTransform(lam=lam), StillCounter()),
        )
        with torch.random.fork_rng(devices=[]):  # seeded sampling, the caller's RNG untouched
            torch.manual_seed(seed + lo)
            grid = chunk["grid"] if shield is not None else None
            chunks.append(_rollout(env, policy, max_steps, beta is not None, grid, escape))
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
        "collisions": torch.cat([c["collisions"] for c in chunks]),
    }


def _rollout(
    env,
    policy,
    max_steps: int,
    stochastic: bool,
    shield_grid: torch.Tensor | None = None,
    escape: StallEscape | None = None,
) -> dict[str, torch.Tensor]:
    """One batch to the end; ``shield_grid`` (the chunk's ``[B, H, W]`` map) turns the
    CS-PIBT shield on, ``escape`` the stall escape.

    Finished envs sit out: under a ``"_step"`` mask while they are at most half of the envs
    stepped, and once they are more, the env continues with the unfinished ones only
    (:meth:`MAiFEnv.subset`), so the instance that fails does not keep the whole batch stepping
    to ``max_steps``. ``alive`` maps the stepped envs to the batch's instances."""
    start = time.perf_counter()
    mode = ExplorationType.RANDOM if stochastic else ExplorationType.DETERMINISTIC
    with set_exploration_type(mode):
        td = env.reset()
        n = td.shape[0]
        positions = [td["agents", "position"].cpu()]
        finished = torch.zeros(n, dtype=torch.bool)
        makespan = torch.full((n,), -1, dtype=torch.int64)
        collisions = torch.zeros(n, dtype=torch.int64)
        alive = torch.arange(n)
        if shield_grid is not None:
            priorities = torch.zeros(td["agents", "position"].shape[:2], dtype=torch.float64)
        for t in range(1, max_steps + 1):
            sitting = finished[alive]
            if 2 * int(sitting.sum()) > alive.numel():
                keep = (~sitting).nonzero().squeeze(-1)
                env = _subset(env, keep)
                td = td[keep.to(td.device)].exclude("_step")
                alive, sitting = alive[keep], sitting[keep]
                if shield_grid is not None:
                    shield_grid, priorities = shield_grid[keep], priorities[keep]
            if bool(sitting.any()):  # finished envs sit out (the env refuses to step them)
                td.set("_step", ~sitting[:, None].to(td.device))
            td = _act(policy, td, sitting)
            if escape is not None:
                _escape_step(td, escape, positions[-1][alive], sitting)
            if shield_grid is not None:
                _shield_step(td, shield_grid, priorities)
            td = env.step(td)
            nxt = td["next"]
            pos = nxt["agents", "position"].cpu()
            last = positions[-1][alive]
            # an agent collided iff the env did not take it where its action pointed
            wanted = last + ACTION_DELTAS[td.get(ACTION_KEY).argmax(-1).cpu()]
            collisions[alive] += ((wanted != pos).any(-1) & ~sitting[:, None]).sum(-1)
            now = positions[-1].clone()
            now[alive] = torch.where(sitting[:, None, None], last, pos)
            positions.append(now)
            done = nxt["done"].reshape(-1).cpu() & ~sitting
            term = nxt["terminated"].reshape(-1).cpu() & done
            makespan[alive[term]] = t
            finished[alive[done]] = True
            if bool(finished.all()):
                break
            if shield_grid is not None:
                priorities = update_priorities(priorities, pos, nxt["agents", "goal"].cpu())
            td = step_mdp(td)
    wall = time.perf_counter() - start
    return {
        "paths": torch.stack(positions, dim=2),
        "success": makespan >= 0,
        "makespan": makespan,
        "runtime_s": torch.full((n,), wall / n, dtype=torch.float64),
        "collisions": collisions,
    }


def _subset(env: TransformedEnv, keep: torch.Tensor) -> TransformedEnv:
    """The rollout's env continued with the envs ``keep`` only (state and transforms)."""
    return TransformedEnv(env.base_env.subset(keep), env.transform.clone())


def _act(policy, td, finished: torch.Tensor):
    """The policy's step on the envs still running only: a finished env sits out of the step,
    so its observations are not run through the network (the policy is most of a step's
    cost, and the env is subset only once most of its envs have finished); the policy's
    entries of a finished env are zero, its action a wait (which the env checks, then undoes
    with the rest of the env's step)."""
    if not bool(finished.any()):
        return policy(td)
    running = (~finished).to(td.device)
    sub = policy(td[running])
    for key in policy.out_keys:
        value = sub.get(key)
        full = torch.zeros((td.shape[0], *value.shape[1:]), dtype=value.dtype, device=value.device)
        full[running] = value
        td.set(key, full)
    td.get(ACTION_KEY)[~running, ..., WAIT] = 1  # the rollout's policies act one-hot
    return td


def _escape_step(td, escape: StallEscape, here: torch.Tensor, sitting: torch.Tensor) -> None:
    """Replace the one-hot actions in ``td`` of the agents of a stall (``escape.escaping`` at
    the agents' cells ``here``, on the CPU, with the env's stall counters; never those of a
    finished env) by draws at the escape's inverse temperature."""
    action = td.get(ACTION_KEY)
    before = action.cpu()
    out = escape.apply(
        before,
        td.get(SCALAR_VALUE_KEY).cpu(),  # escape.actions detaches
        here,
        td.get(("agents", "goal")).cpu(),
        td.get(STILL_KEY)[..., 0].cpu(),
        frozen=sitting,
    )
    if out is not before:
        td.set(ACTION_KEY, out.to(action.device))


def _shield_step(td, grid: torch.Tensor, priorities: torch.Tensor) -> None:
    """Replace the policy's one-hot action in ``td`` by the CS-PIBT shielded one."""
    action = td.get(ACTION_KEY)
    shielded = cs_pibt(
        grid,
        td.get(("agents", "position")).cpu(),
        td.get(SCALAR_VALUE_KEY).detach().cpu().to(torch.float64),
        priorities,
        first=action.argmax(-1).cpu(),
    )
    td.set(ACTION_KEY, torch.nn.functional.one_hot(shielded, action.shape[-1]).to(action))


#: The former name of :func:`policy_rollout` (the same function): it runs the greedy policy
#: unless ``beta`` is given, then the Boltzmann policy.
greedy_rollout = policy_rollout
