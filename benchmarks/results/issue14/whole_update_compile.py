"""Issue 14, fourth session: the whole envelope loss as ONE compiled graph (record of the run).

    PYTHONPATH=src:benchmarks OMP_NUM_THREADS=1 taskset -c 0 \\
        python benchmarks/results/issue14/whole_update_compile.py \\
        --batch 64 --agents 5 --mode inductor --precision fp32 [--profile]

The loss's forward (online prediction, the envelope target's two ``s'`` passes and argmaxes, the
homotopy loss) is re-written as one pure tensor function over ``torch.func.functional_call``,
so dynamo traces it whole (``fullgraph=True``; ``EnvelopeMeanFieldLoss`` itself breaks 18 times
on its input checks and tensordict's ``to_module``); the backward is AOTAutograd's compiled
graph; grad clip, fused Adam and the soft update follow as in the trainer. It is timed against
the library's eager ``fp32`` and ``bf16`` learner steps (``train_throughput.make_learner``) on
the same batch, interleaved, by the thread's CPU clock with one thread. ``--profile`` prints
the step's profile (with inductor's per-kernel records).

Measured (1 thread, 64 x 5, 2026-12-18; x the library's fp32 step of the same run): the one
function eager 1.06x (fp32) / 1.45x (bf16; the library's bf16 1.30x), compiled 0.99x (fp32) /
1.38x (bf16; the library's 1.28x). See benchmarks/README.md, "Learner speed".
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
import torch._inductor.config as inductor_config
from torch.func import functional_call
from train_throughput import make_batch, make_learner

from maif.trainers import builders, load_config


class _Preferences(torch.nn.Module):
    """The head's ``forward_preferences`` as a module's ``forward`` (for ``functional_call``)."""

    def __init__(self, head: torch.nn.Module) -> None:
        super().__init__()
        self.h = head

    def forward(self, *inputs):
        return self.h.forward_preferences(*inputs)


def _split(params, encoder_prefix="module.0.module.", head_prefix="module.1.module."):
    flat = params.flatten_keys(".")
    enc = {k[len(encoder_prefix) :]: v for k, v in flat.items() if k.startswith(encoder_prefix)}
    head = {"h." + k[len(head_prefix) :]: v for k, v in flat.items() if k.startswith(head_prefix)}
    return enc, head


def make_loss_function(encoder, head):
    """``f(online, target, *batch) -> loss``: the envelope loss of ``EnvelopeMeanFieldLoss``
    (double Q, team sum, one-step TD) as one pure function."""
    prefs_head = _Preferences(head)

    def q_values(p_enc, p_head, obs, rel, abar, prefs):
        s = functional_call(encoder, p_enc, (obs, rel))
        return functional_call(prefs_head, p_head, (s, abar, prefs))  # [N, P, M, A, K]

    def loss(pe, ph, te, th, obs, rel, abar, action, nobs, nrel, nabar, prefs, reward, disc, zeta):
        q = q_values(pe, ph, obs, rel, abar, prefs)
        pred = (q * action[:, None, ..., None]).sum(-2).sum(-2)  # [N, P, K]
        with torch.no_grad():
            q_tgt = q_values(te, th, nobs, nrel, nabar, prefs)
            pe_sel = {k: v.detach() for k, v in pe.items()}
            ph_sel = {k: v.detach() for k, v in ph.items()}
            q_sel = q_values(pe_sel, ph_sel, nobs, nrel, nabar, prefs)
            N, P, K = prefs.shape
            a_star = torch.einsum("npk,nqmak->npqma", prefs, q_sel).argmax(-1)  # [N, P, Q, M]
            idx = a_star[..., None, None].expand(*a_star.shape, 1, K)
            shape = (N, P, *q_sel.shape[1:])
            team_sel = q_sel.unsqueeze(1).expand(shape).gather(-2, idx).squeeze(-2).sum(-2)
            q_star = (team_sel * prefs.unsqueeze(2)).sum(-1).argmax(-1)  # [N, P]
            team_tgt = q_tgt.unsqueeze(1).expand(shape).gather(-2, idx).squeeze(-2).sum(-2)
            boot = team_tgt.gather(2, q_star[..., None, None].expand(N, P, 1, K)).squeeze(2)
            target = reward[:, None] + disc[:, None, None] * boot
        err = target - pred
        l_a = err.pow(2).sum(-1)
        l_b = (prefs * err).sum(-1).abs()
        return ((1 - zeta) * l_a.mean(-1)).mean() + (zeta * l_b.mean(-1)).mean()

    return loss


def batch_tensors(loss, data):
    own = data["preference"]
    nxt = data["next"]
    agents, next_agents = data["agents"], nxt["agents"]
    terminated = nxt["terminated"].reshape(len(own), -1)[:, 0].float()
    return (
        agents["observation"],
        agents["relative_position"],
        agents["mean_action"],
        agents["action"].float(),
        next_agents["observation"],
        next_agents["relative_position"],
        next_agents["mean_action"],
        loss._preferences(own),
        next_agents["reward"].sum(-2).float(),
        loss.gamma * (1 - terminated),
        loss.zeta,
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--agents", type=int, default=5)
    p.add_argument("--mode", choices=("eager", "inductor"), default="inductor")
    p.add_argument("--precision", choices=("fp32", "bf16"), default="fp32")
    p.add_argument("--profile", action="store_true")
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    cfg = load_config(["experiment=default"])
    data = make_batch(cfg, a.batch, a.agents, 30 if a.agents <= 5 else 32)
    torch.manual_seed(0)
    _, eager_step = make_learner(cfg, "fp32")
    torch.manual_seed(0)
    _, eager_bf16_step = make_learner(cfg, "bf16")
    torch.manual_seed(0)
    value = builders.make_value_network(cfg.model, cfg.env.fov, precision=a.precision)
    loss = builders.make_loss(value, cfg.loss)
    opt = builders.make_optimizer(loss, cfg.optim)
    soft = builders.make_target_updater(loss, cfg.loss)
    encoder, head = loss.value_network.module[0].module, loss.value_network.module[1].module
    head.check_inputs = False
    fn = make_loss_function(encoder, head)
    if a.mode == "inductor":
        inductor_config.cpp.enable_kernel_profile = a.profile
        fn = torch.compile(fn, dynamic=False, fullgraph=True)
    online = _split(loss.value_network_params)
    target = _split(loss.target_value_network_params)
    params = list(loss.value_network_params.values(True, True))

    def step():
        out = fn(*online, *target, *batch_tensors(loss, data))
        out.backward()
        torch.nn.utils.clip_grad_norm_(params, cfg.optim.grad_clip)
        opt.step()
        opt.zero_grad(set_to_none=True)
        soft.step()

    t = time.perf_counter()
    step()
    print(f"first step (compiles): {time.perf_counter() - t:.1f} s")
    for _ in range(3):
        step()
        eager_step(data)
        eager_bf16_step(data)
    clock = time.thread_time if a.threads == 1 else time.perf_counter
    rates: dict[str, list[float]] = {
        "library fp32": [],
        "library bf16": [],
        f"one function, {a.mode} {a.precision}": [],
    }
    steps = (lambda: eager_step(data), lambda: eager_bf16_step(data), step)
    for _ in range(5):
        for name, fn_step in zip(rates, steps, strict=True):
            t = clock()
            for _ in range(5):
                fn_step()
            rates[name].append(5 / (clock() - t))
    med = {k: statistics.median(v) for k, v in rates.items()}
    base = med["library fp32"]
    for k, v in med.items():
        print(f"{k}: {v:.2f} updates/s ({v / base:.2f}x)")
    if a.profile:
        from torch.profiler import profile

        with profile() as prof:
            for _ in range(5):
                step()
        print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=25))


if __name__ == "__main__":
    main()
