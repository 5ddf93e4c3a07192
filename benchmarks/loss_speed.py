"""CPU speed of the MFC-EQ network and of EnvelopeMeanFieldLoss (forward + backward).

Defaults: 192 transitions x 16 agents, N_omega = 8 sampled preferences (+ the transition's own,
P = 9), the default ``MFQNetwork``. Run::

    python3 benchmarks/loss_speed.py --threads 1
    python3 benchmarks/loss_speed.py --threads 2
    python3 benchmarks/loss_speed.py --threads 2 --precision bf16
    python3 benchmarks/loss_speed.py --threads 1 --demo-ratio 0.25  # + DemonstrationMarginLoss
"""

from __future__ import annotations

import argparse
import json
import time

import torch
from tensordict import TensorDict

from maif.modules import MFQNetwork, make_mfq_value_network, set_precision
from maif.objectives import DemonstrationMarginLoss, EnvelopeMeanFieldLoss


def agents(B: int, M: int) -> TensorDict:
    rel = torch.randint(-8, 9, (B, M, M, 4)).float()
    rel = torch.where(torch.eye(M, dtype=torch.bool)[None, :, :, None], 0.0, rel)
    return TensorDict(
        {
            "observation": torch.randint(0, 2, (B, M, 6, 9, 9), dtype=torch.uint8),
            "relative_position": rel,
            "mean_action": torch.rand(B, M, 5),
        },
        [B, M],
    )


def transitions(B: int, M: int) -> TensorDict:
    lam = torch.rand(B)
    f = torch.zeros(B, 1, dtype=torch.bool)
    td = TensorDict({"preference": torch.stack([lam, 1 - lam], -1), "agents": agents(B, M)}, [B])
    td["agents", "action"] = torch.nn.functional.one_hot(torch.randint(5, (B, M)), 5)
    td["next"] = TensorDict({"agents": agents(B, M), "done": f, "terminated": f}, [B])
    td["next", "agents", "reward"] = torch.randn(B, M, 2)
    return td


def timeit(fn, repeats: int) -> float:
    fn()  # warm-up
    t0 = time.perf_counter()
    for _ in range(repeats):
        fn()
    return (time.perf_counter() - t0) / repeats


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--batch", type=int, default=192)
    p.add_argument("--agents", type=int, default=16)
    p.add_argument("--num-preferences", type=int, default=8)
    p.add_argument("--threads", type=int, default=torch.get_num_threads())
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument(
        "--demo-ratio",
        type=float,
        default=0.0,
        help="also time DemonstrationMarginLoss with this share of demo rows in the batch",
    )
    p.add_argument("--precision", choices=["fp32", "bf16"], default="fp32")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    B, M = args.batch, args.agents

    net = set_precision(MFQNetwork(), args.precision)
    value_net = make_mfq_value_network(net)
    loss = EnvelopeMeanFieldLoss(value_net, num_preferences=args.num_preferences)
    loss.make_value_estimator(gamma=0.99)
    data = transitions(B, M)
    n_params = sum(q.numel() for q in net.parameters())

    obs, rel = data["agents", "observation"], data["agents", "relative_position"]
    ma, pref = data["agents", "mean_action"], data["preference"]

    def net_fwd():
        with torch.no_grad():
            net(obs, rel, ma, pref)

    def net_fwd_bwd():
        net.zero_grad()
        net(obs, rel, ma, pref).sum().backward()

    def loss_fwd():
        with torch.no_grad():
            loss(data)

    def loss_fwd_bwd():
        loss.zero_grad()
        out = loss(data)
        (out["loss_a"] + out["loss_b"]).backward()

    t_net = timeit(net_fwd, args.repeats)
    res = {
        "threads": args.threads,
        "precision": args.precision,
        "batch": B,
        "agents": M,
        "P": args.num_preferences + 1,
        "params": n_params,
        "net_forward_s": round(t_net, 4),
        "net_forward_ms_per_1000_agent_obs": round(1000 * t_net / (B * M) * 1000, 2),
        "net_forward_backward_s": round(timeit(net_fwd_bwd, args.repeats), 4),
        "loss_forward_s": round(timeit(loss_fwd, args.repeats), 4),
        "loss_forward_backward_s": round(timeit(loss_fwd_bwd, args.repeats), 4),
    }
    if args.demo_ratio > 0:
        margin = DemonstrationMarginLoss(value_net)
        n_demo = round(args.demo_ratio * B)
        data["demo"] = (torch.arange(B) < n_demo)[:, None]

        def margin_fwd_bwd():
            margin.zero_grad()
            margin(data)["loss_demo"].backward()

        def both_fwd_bwd():
            loss.zero_grad()
            out = loss(data).update(margin(data))
            sum(v for k, v in out.items() if k.startswith("loss_")).backward()

        res["demo_rows"] = n_demo
        res["margin_forward_backward_s"] = round(timeit(margin_fwd_bwd, args.repeats), 4)
        res["loss_plus_margin_forward_backward_s"] = round(timeit(both_fwd_bwd, args.repeats), 4)
    print(json.dumps(res))


if __name__ == "__main__":
    main()
