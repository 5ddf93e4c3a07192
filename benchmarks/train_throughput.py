"""Training throughput of the `default` config: collector frames/s and learner updates/s.

    python benchmarks/train_throughput.py [--frames 4096] [--updates 50] [--collectors 1 2]

A frame is one step of one environment (M agent-steps). Collection runs the Boltzmann policy
of an untrained network through torchrl collectors at the first curriculum level; the learner
figure is forward + backward + Adam + soft update of the envelope loss on a full batch.
"""

from __future__ import annotations

import argparse
import platform
import time

import torch

from maif.trainers import builders, load_config


def collect_rate(cfg, num_collectors: int, frames: int) -> float:
    cfg.collector.num_collectors = num_collectors
    value = builders.make_value_network(cfg.model, cfg.env.fov)
    policy = builders.make_policy(value, cfg.exploration)
    map_size, agents = cfg.curriculum.levels[0].map_size, cfg.curriculum.levels[0].num_agents
    col = builders.make_collector(
        cfg.env, cfg.collector, policy, map_size, agents, 0, -1, gamma=cfg.loss.gamma
    )
    it = iter(col)
    next(it)  # warm-up: worker start, first resets
    n, t = 0, time.perf_counter()
    while n < frames:
        n += next(it).numel()
    rate = n / (time.perf_counter() - t)
    col.shutdown()
    return rate


def update_rate(cfg, updates: int) -> tuple[float, int]:
    value = builders.make_value_network(cfg.model, cfg.env.fov)
    policy = builders.make_policy(value, cfg.exploration)
    loss = builders.make_loss(value, cfg.loss)
    opt = builders.make_optimizer(loss, cfg.optim)
    target = builders.make_target_updater(loss, cfg.loss)
    lv = cfg.curriculum.levels[0]
    env = builders.make_env(cfg.env, lv.map_size, lv.num_agents, 0, gamma=cfg.loss.gamma)
    data = env.rollout(
        max(4, cfg.buffer.batch_size // cfg.env.num_envs + 1), policy, break_when_any_done=False
    )
    batch = data.reshape(-1)[: cfg.buffer.batch_size].select(*loss.in_keys, strict=False)
    for i in range(updates + 3):
        if i == 3:
            t = time.perf_counter()
        out = loss(batch)
        (out["loss_a"] + out["loss_b"]).backward()
        opt.step()
        opt.zero_grad()
        target.step()
    return updates / (time.perf_counter() - t), batch.shape[0]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--experiment", default="default")
    p.add_argument("--frames", type=int, default=4096)
    p.add_argument("--updates", type=int, default=50)
    p.add_argument("--collectors", type=int, nargs="+", default=[1, 2])
    a = p.parse_args()
    torch.set_num_threads(2)
    cfg = load_config([f"experiment={a.experiment}"])
    lv = cfg.curriculum.levels[0]
    print(
        f"# train throughput, experiment={a.experiment}: {lv.map_size}x{lv.map_size}, "
        f"{lv.num_agents} agents, {cfg.env.num_envs} envs per worker; "
        f"{platform.processor() or platform.machine()}, torch threads 2\n"
    )
    print("| num_collectors | env frames/s | agent-steps/s |\n|---|---|---|")
    for n in a.collectors:
        r = collect_rate(load_config([f"experiment={a.experiment}"]), n, a.frames)
        print(f"| {n} | {r:,.0f} | {r * lv.num_agents:,.0f} |")
    u, bs = update_rate(cfg, a.updates)
    print(
        f"\nlearner: {u:.2f} updates/s at batch {bs} transitions x {lv.num_agents} agents, "
        f"N_omega={cfg.loss.num_preferences} ({u * bs:,.0f} transitions/s)"
    )


if __name__ == "__main__":
    main()
