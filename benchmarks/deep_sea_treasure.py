"""EnvelopeMeanFieldLoss on mo-gymnasium's deep-sea-treasure-v0 against its known CCS.

One agent (M = 1): the submarine's cell is one-hot encoded into ``("agents", "observation")``
``[B, 1, 121]`` uint8, ``relative_position`` is zeros ``[B, 1, 1, 4]``, ``mean_action`` is zeros
``[B, 1, 4]``, the reward ``(treasure, time)`` sits at ``("next", "agents", "reward")``. The
Q-network is the MFC-EQ head over a small MLP state encoder; the loss, policies, homotopy and
target updates are the library's. Greedy discounted returns at evenly spaced preferences
``omega = (lam, 1 - lam)`` are compared with the discounted convex coverage set built from the
environment's own Pareto front (``env.unwrapped.pareto_front(gamma)``).

What makes it robust (benchmarks/results/learner.md has the measurements), all on the benchmark
side; the loss is unchanged:

* rewards divided by 20 per objective inside the wrapper (the agent's preference is mapped
  accordingly, :func:`agent_preference`; returns are reported on the raw rewards);
* half the training episodes start at a random free cell (exploring starts), so wall-bumping
  loops far from the usual paths are visited and their overestimated values corrected;
* the homotopy stops at ``zeta = 0.5``: with ``zeta -> 1`` only ``omega^T Q(., omega)`` is
  trained, the rest of the vector drifts, and the envelope's max over other preferences
  ``omega'`` picks up that drift (time values turned positive, treasures above 23.7);
* epsilon and zeta schedules are in absolute steps, so ``--steps`` only adds training.

Run::

    python3 benchmarks/deep_sea_treasure.py --seed 0
    python3 benchmarks/deep_sea_treasure.py --seed 0 --steps 10000 --eval-every 2000
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import mo_gymnasium as mo_gym
import numpy as np
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives import HardUpdate, SoftUpdate

from maif.modules import (
    MFQNetwork,
    MLPStateEncoder,
    PreferenceConditionedHead,
    make_mfq_policy,
    make_mfq_value_network,
    set_precision,
)
from maif.objectives import EnvelopeMeanFieldLoss, HomotopySchedule

SIDE = 11
NUM_ACTIONS = 4


@dataclasses.dataclass
class Config:
    steps: int = 6000  # gradient steps (one per vector-env step)
    num_envs: int = 16
    batch_size: int = 64
    buffer_size: int = 50_000
    warmup: int = 300  # transitions before learning
    lr: float = 1e-3
    lr_end: float = 1.0  # learning rate at the last step, as a fraction of lr (linear decay)
    gamma: float = 0.99
    tau: float = 0.01
    target_every: int = 0  # > 0: hard target update every this many steps instead of SoftUpdate
    num_preferences: int = 8
    eps_init: float = 1.0
    eps_end: float = 0.05
    eps_steps: int = 1500  # steps to anneal epsilon (absolute: longer runs only add steps)
    homotopy_steps: int = 3000  # steps over which zeta goes 0 -> zeta_end
    zeta_end: float = 0.5  # zeta -> 1 lets the vector Q drift off omega (see learner.md)
    treasure_scale: float = 20.0  # the agent sees reward / scale, per objective
    time_scale: float = 20.0
    exploring_starts: float = 0.5  # fraction of training episodes started at a random free cell
    grad_clip: float = 0.0  # > 0: clip the gradient norm
    hidden: int = 64
    eval_points: int = 101
    eval_every: int = 0  # steps between callback evaluations (0: none)
    seed: int = 0
    precision: str = "fp32"  # fp32 | bf16: maif.modules.set_precision of the value network


def _agents(obs: np.ndarray) -> TensorDict:
    """Agent group ``[B, 1]`` of the MAiF keys for DST positions ``obs [B, 2]``."""
    B = len(obs)
    idx = torch.as_tensor(obs[:, 0] * SIDE + obs[:, 1], dtype=torch.long)
    one_hot = torch.nn.functional.one_hot(idx, SIDE * SIDE).to(torch.uint8)
    return TensorDict(
        {
            "observation": one_hot.reshape(B, 1, SIDE * SIDE),
            "relative_position": torch.zeros(B, 1, 1, 4),
            "mean_action": torch.zeros(B, 1, NUM_ACTIONS),
        },
        [B, 1],
    )


def _reset(env, rng: np.random.Generator, exploring_starts: float, seed=None) -> np.ndarray:
    """Reset ``env``; with probability ``exploring_starts`` move the submarine to a random free
    (non-treasure, non-seabed) cell. Training only: evaluation always starts at the top-left."""
    obs = env.reset(seed=seed)[0]
    if exploring_starts > 0 and rng.random() < exploring_starts:
        free = np.argwhere(env.unwrapped.sea_map == 0)
        cell = free[rng.integers(len(free))].astype(obs.dtype)
        env.unwrapped.current_state = cell.copy()
        obs = cell
    return obs


def _lam_to_pref(lam: torch.Tensor) -> torch.Tensor:
    return torch.stack([lam, 1 - lam], -1)


def make_value_network(hidden: int = 64):
    encoder = MLPStateEncoder(SIDE * SIDE, hidden=hidden, out_features=hidden)
    head = PreferenceConditionedHead(hidden, num_actions=NUM_ACTIONS, hidden=128)
    return make_mfq_value_network(
        MFQNetwork(encoder, head), encoder_in_keys=[("agents", "observation")]
    )


def convex_coverage_set(front: list[np.ndarray]) -> np.ndarray:
    """Points of ``front`` that maximise ``omega^T v`` for some ``omega = (lam, 1-lam)``."""
    pts = np.asarray(front, dtype=np.float64)
    lams = np.linspace(0.0, 1.0, 100_001)
    w = np.stack([lams, 1 - lams], -1)
    best = (w @ pts.T).argmax(-1)
    return pts[np.unique(best)]


def agent_preference(lams: torch.Tensor, scale=(1.0, 1.0)) -> torch.Tensor:
    """The agent's preference for ``omega = (lam, 1 - lam)`` on the raw rewards.

    The agent sees ``r / scale``; ``omega^T r = sum_k omega_k scale_k (r_k / scale_k)``, so its
    preference is ``omega * scale`` renormalised to the simplex.
    """
    w = _lam_to_pref(lams) * torch.as_tensor(scale, dtype=lams.dtype)
    return w / w.sum(-1, keepdim=True)


def greedy_returns(
    value_net, lams: torch.Tensor, gamma: float, max_steps: int = 100, scale=(1.0, 1.0)
) -> np.ndarray:
    """Discounted raw vector returns ``[L, 2]`` of the greedy policy at each preference."""
    policy = make_mfq_policy(value_net, exploration="greedy")
    envs = [mo_gym.make("deep-sea-treasure-v0") for _ in lams]
    obs = np.stack([e.reset(seed=0)[0] for e in envs])
    ret = np.zeros((len(lams), 2))
    alive = np.ones(len(lams), dtype=bool)
    disc = 1.0
    pref = agent_preference(lams, scale)
    for _ in range(max_steps):
        td = TensorDict({"preference": pref, "agents": _agents(obs)}, [len(lams)])
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            act = policy(td)["agents", "action"].argmax(-1)[:, 0].numpy()
        for i, e in enumerate(envs):
            if not alive[i]:
                continue
            o, r, term, trunc, _ = e.step(int(act[i]))
            ret[i] += disc * r
            obs[i] = o
            alive[i] = not (term or trunc)
        disc *= gamma
        if not alive.any():
            break
    return ret


def evaluate(value_net, cfg: Config) -> dict:
    """CCS points found and the mean utility gap over ``cfg.eval_points`` preferences."""
    env = mo_gym.make("deep-sea-treasure-v0")
    ccs = convex_coverage_set(env.unwrapped.pareto_front(cfg.gamma))
    lams = torch.linspace(0.0, 1.0, cfg.eval_points)
    rets = greedy_returns(value_net, lams, cfg.gamma, scale=(cfg.treasure_scale, cfg.time_scale))
    w = _lam_to_pref(lams).double().numpy()
    optimum = (w @ ccs.T).max(-1)
    achieved = (w * rets).sum(-1)
    gap = optimum - achieved
    found = [bool(np.isclose(rets, p, atol=1e-3).all(-1).any()) for p in ccs]
    # which CCS points are optimal at the evaluated preferences (reachable by this grid)
    reachable = np.unique((w @ ccs.T).argmax(-1))
    return {
        "ccs": ccs.round(3).tolist(),
        "found": found,
        "num_found": int(sum(found)),
        "num_ccs": len(ccs),
        "num_reachable_on_grid": len(reachable),
        "num_found_of_reachable": int(sum(found[i] for i in reachable)),
        "mean_utility_gap": float(gap.mean()),
        "max_utility_gap": float(gap.max()),
        # the share of preferences whose greedy return is within 1.0 of the optimal utility (a
        # neighbouring CCS point or better; a looping or wrong-treasure policy is ~20-60 off)
        "share_within_1": float((gap < 1.0).mean()),
        "mean_optimal_utility": float(optimum.mean()),
    }


def train(cfg: Config, callback=None):
    """Train the value network; returns it and a log of (step, loss).

    ``callback(step, value_net)`` runs every ``cfg.eval_every`` steps when both are set.
    """
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed)
    value_net = set_precision(make_value_network(cfg.hidden), cfg.precision)
    loss = EnvelopeMeanFieldLoss(value_net, num_preferences=cfg.num_preferences)
    loss.make_value_estimator(gamma=cfg.gamma)
    updater = (
        HardUpdate(loss, value_network_update_interval=cfg.target_every)
        if cfg.target_every > 0
        else SoftUpdate(loss, tau=cfg.tau)
    )
    scale = np.array([cfg.treasure_scale, cfg.time_scale], dtype=np.float32)
    homotopy = HomotopySchedule(loss, max(1, cfg.homotopy_steps), end=cfg.zeta_end)
    policy = make_mfq_policy(
        value_net,
        exploration="epsilon",
        eps_init=cfg.eps_init,
        eps_end=cfg.eps_end,
        annealing_num_steps=max(1, cfg.eps_steps),
    )
    optim = torch.optim.Adam(loss.parameters(), lr=cfg.lr)
    lr_sched = torch.optim.lr_scheduler.LinearLR(
        optim, start_factor=1.0, end_factor=cfg.lr_end, total_iters=max(1, cfg.steps)
    )
    rb = ReplayBuffer(storage=LazyTensorStorage(cfg.buffer_size), batch_size=cfg.batch_size)

    B = cfg.num_envs
    envs = [mo_gym.make("deep-sea-treasure-v0") for _ in range(B)]
    rng = np.random.default_rng(cfg.seed)
    obs = np.stack(
        [_reset(e, rng, cfg.exploring_starts, seed=cfg.seed + i) for i, e in enumerate(envs)]
    )
    lam = torch.rand(B)
    log = []
    for step in range(cfg.steps):
        pref = _lam_to_pref(lam)
        td = TensorDict({"preference": pref, "agents": _agents(obs)}, [B])
        with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
            action = policy(td)["agents", "action"]
        act = action.argmax(-1)[:, 0].numpy()
        next_obs = obs.copy()
        rew = np.zeros((B, 2), dtype=np.float32)
        term = np.zeros(B, dtype=bool)
        trunc = np.zeros(B, dtype=bool)
        for i, e in enumerate(envs):
            o, r, te, tr, _ = e.step(int(act[i]))
            next_obs[i], rew[i], term[i], trunc[i] = o, r / scale, te, tr
        done = term | trunc
        t = torch.as_tensor(term).unsqueeze(-1)
        d = torch.as_tensor(done).unsqueeze(-1)
        nxt = TensorDict(
            {
                "agents": _agents(next_obs),
                "done": d,
                "terminated": t,
                "truncated": torch.as_tensor(trunc).unsqueeze(-1),
            },
            [B],
        )
        nxt["agents", "reward"] = torch.as_tensor(rew).unsqueeze(1)
        nxt["agents", "done"] = d.unsqueeze(1)
        nxt["agents", "terminated"] = t.unsqueeze(1)
        transition = td.select("preference", "agents")
        transition["agents", "action"] = action
        transition["next"] = nxt
        transition = transition.exclude(
            ("agents", "action_value"),
            ("agents", "state_embedding"),
            ("agents", "scalar_action_value"),
            ("agents", "chosen_action_value"),
        )
        rb.extend(transition)
        # reset finished envs with a fresh preference
        for i in np.nonzero(done)[0]:
            next_obs[i] = _reset(envs[i], rng, cfg.exploring_starts)
            lam[i] = torch.rand(())
        obs = next_obs
        policy[-1].step(1)

        if len(rb) >= cfg.warmup:
            batch = rb.sample()
            out = loss(batch)
            total = out["loss_a"] + out["loss_b"]
            optim.zero_grad()
            total.backward()
            if cfg.grad_clip > 0:
                torch.nn.utils.clip_grad_norm_(loss.parameters(), cfg.grad_clip)
            optim.step()
            lr_sched.step()
            updater.step()
            homotopy.step()
            if step % 500 == 0:
                log.append((step, float(total)))
        if callback is not None and cfg.eval_every and (step + 1) % cfg.eval_every == 0:
            callback(step + 1, value_net)
    return value_net, log


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    for f in dataclasses.fields(Config):
        parser.add_argument(
            f"--{f.name.replace('_', '-')}", type=type(f.default), default=f.default
        )
    parser.add_argument(
        "--threads", type=int, default=1, help="torch threads (1 suits small matmuls)"
    )
    args = parser.parse_args()
    cfg = Config(**{f.name: getattr(args, f.name) for f in dataclasses.fields(Config)})
    torch.set_num_threads(args.threads)
    checkpoints = []

    def checkpoint(step, net):
        r = evaluate(net, cfg)
        checkpoints.append(
            {
                "step": step,
                "num_found": r["num_found"],
                "extremes": r["found"][0] and r["found"][-1],
                "gap": round(r["mean_utility_gap"], 3),
                "share_within_1": r["share_within_1"],
            }
        )

    t0 = time.perf_counter()
    value_net, log = train(cfg, checkpoint)
    train_s = time.perf_counter() - t0
    res = evaluate(value_net, cfg)
    res["train_s"] = round(train_s, 1)
    res["checkpoints"] = checkpoints
    res["config"] = dataclasses.asdict(cfg)
    res["loss_log"] = log
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
