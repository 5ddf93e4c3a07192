"""Training throughput, fp32 vs bf16 side by side: learner updates/s, collection frames/s, roofline.

    python3 benchmarks/train_throughput.py --threads 1 [--repeats 5] [--frames 2048]
    python3 benchmarks/train_throughput.py --threads 1 --compile --clock cpu --skip-collection

One run measures, interleaving the variants round by round (so a busy shared machine slows
them alike and the ratios hold):

* learner updates/s (envelope loss forward + backward, grad clip, Adam, soft target update on
  a fixed batch) of the ``default`` model at batch 64 x 5 agents (the ``default`` preset) and at
  the paper's 192 transitions x 16 agents, for three variants: ``before`` (float32 and the
  head evaluated on the concatenated ``[s, abar, omega]`` for every preference, as the code was
  before issue 14), ``fp32`` and ``bf16`` (the current code in each precision); with
  ``--compile`` also ``fp32+compile`` and ``bf16+compile``: the state encoder's ``forward`` and
  the head's ``forward_preferences`` under ``torch.compile`` (inductor, ``dynamic=False``,
  ``fullgraph=True``; the head's host-syncing simplex check off, the loss checks its inputs),
  with the compilation time of each variant's first update;
* the achieved GFLOP/s of each learner step (matmul + convolution FLOPs counted by
  ``torch.utils.flop_counter``) beside the machine's 2048^2 matmul peaks in fp32 and bf16;
* collection frames/s of the ``default`` preset (its epsilon-greedy policy, untrained network)
  with 1 and 2 collectors, fp32 vs bf16, at the preset's 16 envs per collector and at 64.
  An untrained network almost never reaches the goals, so its envs reset only at the step limit;
  ``--checkpoint PATH`` (e.g. the packaged model) collects with a trained network instead, whose
  episodes end as a training run's do (resets, which load a new instance, then count), and
  ``--level L M`` sets the map size and team of the collection, ``--set KEY=VALUE ...`` any other
  preset key (e.g. ``exploration.eps_init=0.2 exploration.eps_end=0.2``, a fine-tune's epsilon:
  the preset's starts at 1, random moves that rarely finish).

A frame is one step of one environment (M agent-steps). ``--clock cpu`` times the learner by
the main thread's CPU time (``time.thread_time``) instead of the wall clock: on a machine whose
cores other jobs share, the time the process waits for a core then stays out of the figures
(only meaningful with ``--threads 1``; compilation runs in worker processes and is reported
in wall seconds). Prints a markdown report.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

import torch
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils._pytree import tree_map
from torch.utils.flop_counter import flop_registry

from maif.modules import PreferenceConditionedHead
from maif.trainers import builders, load_config


class BeforeHead(PreferenceConditionedHead):
    """The head as it was before issue 14: one linear layer on ``cat([s, abar, omega])``.

    ``forward_preferences = None`` makes the loss expand the state over the ``P`` preferences.
    """

    forward_preferences = None

    def forward(self, state, mean_action, preference):
        if preference.ndim == state.ndim - 1:
            preference = preference.unsqueeze(-2)
        preference = preference.to(state.dtype).expand(*state.shape[:-1], self.num_objectives)
        q = self.net(torch.cat([state, mean_action.to(state.dtype), preference], -1))
        return q.reshape(*state.shape[:-1], self.num_actions, self.num_objectives)


def compile_network(loss, backend: str = "inductor") -> None:
    """``torch.compile`` the loss's state encoder and multi-preference head in place.

    Both trace as one graph each (``torch._dynamo.explain``: no graph break) once the head's
    simplex check, a data-dependent branch, is off; ``dynamic=False`` specialises on the
    batch's shapes, and the online / target parameters swapped in by the loss are graph inputs
    (4 graphs per learner: encoder and head, each with and without gradients; no recompile).
    """
    encoder, head = (m.module for m in loss.value_network.module)
    head.check_inputs = False
    kwargs = dict(backend=backend, dynamic=False, fullgraph=True)
    encoder.forward = torch.compile(encoder.forward, **kwargs)
    head.forward_preferences = torch.compile(head.forward_preferences, **kwargs)


def make_learner(cfg, variant: str):
    precision, _, mode = variant.partition("+")
    precision = "fp32" if precision == "before" else precision
    value = builders.make_value_network(cfg.model, cfg.env.fov, precision=precision)
    if variant == "before":
        net = value.module[1].module
        old = BeforeHead(net.net[0].in_features - 7, hidden=cfg.model.hidden)
        old.load_state_dict(net.state_dict())
        value.module[1].module = old
    loss = builders.make_loss(value, cfg.loss)
    if mode == "compile":
        compile_network(loss)
    opt = builders.make_optimizer(loss, cfg.optim)
    target = builders.make_target_updater(loss, cfg.loss)
    params = list(loss.value_network_params.values(True, True))

    def step(batch):
        out = loss(batch)
        (out["loss_a"] + out["loss_b"]).backward()
        torch.nn.utils.clip_grad_norm_(params, cfg.optim.grad_clip)
        opt.step()
        opt.zero_grad(set_to_none=True)
        target.step()

    return loss, step


def make_batch(cfg, batch: int, agents: int, map_size: int):
    """``batch`` transitions of ``agents`` agents from a rollout of the untrained policy."""
    env_cfg = type(cfg.env)(**{**vars(cfg.env), "num_envs": 16})
    env = builders.make_env(env_cfg, map_size, agents, 0, gamma=cfg.loss.gamma)
    value = builders.make_value_network(cfg.model, cfg.env.fov)
    policy = builders.make_policy(value, cfg.exploration)
    data = env.rollout(batch // 16 + 1, policy, break_when_any_done=False)
    loss = builders.make_loss(value, cfg.loss)
    return data.reshape(-1)[:batch].select(*loss.in_keys, strict=False).clone()


class _CountFlops(TorchDispatchMode):
    """Matmul / convolution FLOPs of the aten ops run under it (``torch.utils.flop_counter``'s
    formulas; its ``FlopCounterMode`` cannot track modules whose parameters are tensordicts)."""

    def __init__(self) -> None:
        super().__init__()
        self.flops = 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        out = func(*args, **kwargs)
        packet = func._overloadpacket
        if packet in flop_registry:
            shape = lambda x: x.shape if isinstance(x, torch.Tensor) else x  # noqa: E731
            self.flops += flop_registry[packet](
                *tree_map(shape, args), **tree_map(shape, kwargs), out_val=tree_map(shape, out)
            )
        return out


def step_flops(step, batch) -> int:
    with _CountFlops() as fc:
        step(batch)
    return fc.flops


def matmul_peak(dtype: torch.dtype, n: int = 2048, reps: int = 5, clock=time.perf_counter) -> float:
    a, b = torch.randn(n, n, dtype=dtype), torch.randn(n, n, dtype=dtype)
    a @ b
    t = clock()
    for _ in range(reps):
        a @ b
    return 2 * n**3 * reps / (clock() - t) / 1e9


def learner_section(
    cfg,
    batch: int,
    agents: int,
    map_size: int,
    repeats: int,
    updates: int,
    variants=("before", "fp32", "bf16"),
    clock=time.perf_counter,
):
    """``variant -> (updates/s, FLOPs per update, seconds of the first update)``."""
    data = make_batch(cfg, batch, agents, map_size)
    steps, first = {}, {}
    for v in variants:
        torch.manual_seed(0)
        steps[v] = make_learner(cfg, v)[1]
        t = time.perf_counter()
        steps[v](data)  # compiles the +compile variants
        first[v] = time.perf_counter() - t
        steps[v](data)  # warm-up (oneDNN primitives, allocator)
    flops = {v: step_flops(steps[v], data) for v in variants if "+" not in v}
    rates: dict[str, list[float]] = {v: [] for v in variants}
    for _ in range(repeats):
        for v in variants:
            t = clock()
            for _ in range(updates):
                steps[v](data)
            rates[v].append(updates / (clock() - t))
    # a compiled step runs the same FLOPs as its eager precision (the flop counter cannot see
    # inside inductor's kernels)
    return {
        v: (statistics.median(rates[v]), flops[v.partition("+")[0]], first[v]) for v in variants
    }


def collect_rate(
    cfg, precision: str, num_collectors: int, num_envs: int, frames: int, checkpoint=None
) -> float:
    cfg.collector.num_collectors = num_collectors
    cfg.env.num_envs = num_envs
    if checkpoint:
        from maif.modules import set_precision
        from maif.solvers.learned import load_policy_network

        value = set_precision(load_policy_network(checkpoint)[0], precision)
    else:
        value = builders.make_value_network(cfg.model, cfg.env.fov, precision=precision)
    policy = builders.make_policy(value, cfg.exploration)
    lv = cfg.curriculum.levels[0]
    # a network with the stall input (model.still_steps > 0) reads the envs' stall counters
    still = any(getattr(m, "still_steps", 0) > 0 for m in value.modules())
    col = builders.make_collector(
        cfg.env,
        cfg.collector,
        policy,
        lv.map_size,
        lv.num_agents,
        0,
        -1,
        gamma=cfg.loss.gamma,
        still=still,
    )
    try:
        it = iter(col)
        next(it)  # warm-up: worker start, first resets
        n, t = 0, time.perf_counter()
        while n < frames:
            n += next(it).numel()
        return n / (time.perf_counter() - t)
    finally:
        col.shutdown()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--experiment", default="default")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--repeats", type=int, default=5, help="interleaved rounds per measurement")
    p.add_argument("--updates", type=int, default=5, help="updates per round")
    p.add_argument("--frames", type=int, default=2048, help="frames per collection round")
    p.add_argument("--collectors", type=int, nargs="+", default=[1, 2])
    p.add_argument("--num-envs", type=int, nargs="+", default=[16, 64])
    p.add_argument("--precisions", nargs="+", default=["fp32", "bf16"], help="of the collection")
    p.add_argument("--checkpoint", help="collect with this checkpoint's network (see above)")
    p.add_argument("--level", type=int, nargs=2, metavar=("L", "M"), help="collection level")
    p.add_argument("--set", nargs="+", default=[], metavar="KEY=VALUE", help="collection config")
    p.add_argument("--skip-collection", action="store_true")
    p.add_argument("--skip-learner", action="store_true")
    p.add_argument(
        "--compile", action="store_true", help="also fp32+compile and bf16+compile (minutes)"
    )
    p.add_argument(
        "--clock", choices=("wall", "cpu"), default="wall", help="learner timing (see above)"
    )
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    print(
        f"# train throughput, experiment={a.experiment}; "
        f"{platform.processor() or platform.machine()}, torch {torch.__version__}, "
        f"{a.threads} thread(s), medians of {a.repeats} interleaved rounds, "
        f"learner clock {a.clock}\n"
    )
    if not a.skip_learner:
        learner_report(a)
    if not a.skip_collection:
        collection_report(a)


def learner_report(a) -> None:
    """Updates/s and GFLOP/s of each learner variant beside the machine's matmul peaks."""
    cfg = load_config([f"experiment={a.experiment}"])
    clock = time.thread_time if a.clock == "cpu" else time.perf_counter
    peak = {
        dt: matmul_peak(d, clock=clock)
        for dt, d in (("fp32", torch.float32), ("bf16", torch.bfloat16))
    }
    print(
        f"matmul 2048^2 peak: fp32 {peak['fp32']:,.0f} GFLOP/s, bf16 {peak['bf16']:,.0f} GFLOP/s\n"
    )
    variants = ["before", "fp32", "bf16"]
    if a.compile:
        variants += ["fp32+compile", "bf16+compile"]
    lv = cfg.curriculum.levels[0]
    print(
        "| batch | variant | updates/s | x before | x fp32 | GFLOP per update | GFLOP/s "
        "| % of fp32 peak | % of bf16 peak | first update (s) |\n"
        "|---|---|---|---|---|---|---|---|---|---|"
    )
    sizes = ((cfg.buffer.batch_size, lv.num_agents, lv.map_size), (192, 16, 48))
    for batch, agents, map_size in sizes:
        res = learner_section(
            cfg, batch, agents, map_size, a.repeats, a.updates, variants, clock=clock
        )
        base, fp32 = res["before"][0], res["fp32"][0]
        for v, (rate, flops, first) in res.items():
            gflops = rate * flops / 1e9
            print(
                f"| {batch} x {agents} | {v} | {rate:.2f} | {rate / base:.2f} | "
                f"{rate / fp32:.2f} | {flops / 1e9:.2f} | {gflops:,.0f} | "
                f"{100 * gflops / peak['fp32']:.0f} % | {100 * gflops / peak['bf16']:.0f} % | "
                f"{first:.1f} |"
            )


def collection_report(a) -> None:
    """Frames/s per (num_envs, collectors, precision); ``x first`` is the ratio to the first
    ``--num-envs`` with the same collectors and precision."""
    overrides = [f"experiment={a.experiment}", *a.set]
    if a.level:
        overrides.append(f"curriculum.levels=[{{map_size:{a.level[0]},num_agents:{a.level[1]}}}]")
    cfg = load_config(overrides)
    lv = cfg.curriculum.levels[0]
    net = f"the network of {a.checkpoint}" if a.checkpoint else "an untrained network"
    net += (", " + " ".join(a.set)) if a.set else ""
    print(
        f"\ncollection, {lv.map_size}x{lv.map_size}, {lv.num_agents} agents, policy "
        f"{cfg.exploration.kind} on {net}, preset num_envs {cfg.env.num_envs}:\n\n| num_envs | "
        f"collectors | precision | env frames/s | agent-steps/s | x {a.num_envs[0]} envs |\n"
        "|---|---|---|---|---|---|"
    )
    rates: dict[tuple, list[float]] = {}
    keys = [(e, n, pr) for e in a.num_envs for n in a.collectors for pr in a.precisions]
    for _ in range(max(1, a.repeats // 2)):
        for key in keys:
            cfg_k = load_config(overrides)
            rate = collect_rate(cfg_k, key[2], key[1], key[0], a.frames, a.checkpoint)
            rates.setdefault(key, []).append(rate)
    for e, n, pr in keys:
        r = statistics.median(rates[(e, n, pr)])
        first = statistics.median(rates[(a.num_envs[0], n, pr)])
        print(f"| {e} | {n} | {pr} | {r:,.0f} | {r * lv.num_agents:,.0f} | {r / first:.2f} |")


if __name__ == "__main__":
    main()
