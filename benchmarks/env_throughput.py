"""Environment throughput: agent-steps/s of ``MAiFEnv`` (random actions) vs POGEMA 1.4.0.

maif side: ``MAiFEnv(generator=InstanceGenerator(L, f, M), batch_size=[B])`` in sampled mode,
``env.step(td)`` through TorchRL's public API with pre-generated random one-hot actions (resets
excluded; ``max_steps`` is set beyond the timed horizon so nothing truncates), and the time of
one ``env.reset()`` of all ``B`` envs (sampling ``B`` instances and their BFS maps; timed once,
it dominates the run time for 64x64 / 64 agents). For the largest ``B`` it also times the raw
``env._step`` and ``env.step`` + ``step_mdp`` (the collector's loop), to show what TorchRL's
wrapper costs.

POGEMA side: one ``pogema_v0`` env with the same map size, agent count and density,
``obs_radius=4`` (a 9x9 view, 3 channels vs maif's 6), ``on_target="nothing"`` (maif does not
remove agents at their goals), random actions; run in its own virtual environment
``benchmarks/.pogema-venv`` as a subprocess of this very file (``--pogema-worker``, which needs
no torch), printing one JSON number.

Each number is the best of ``--repeats`` timed blocks (the machine is shared; the best block is
the least disturbed one).

Usage::

    python3 benchmarks/env_throughput.py --setup-pogema   # once: venv + pogema==1.4.0
    python3 benchmarks/env_throughput.py                  # full table
    python3 benchmarks/env_throughput.py --quick          # a fast smoke run
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
VENV = HERE / ".pogema-venv"
VENV_PY = VENV / "bin" / "python"

#: (L, f, M, density, batch sizes)
SETTINGS = [(48, 9, 16, 0.1, (1, 16, 64, 256)), (64, 11, 64, 0.1, (1, 16, 64, 256))]
QUICK_SETTINGS = [(48, 9, 16, 0.1, (1, 64)), (64, 11, 64, 0.1, (4,))]


# ---------------------------------------------------------------------- POGEMA (venv side)
def pogema_worker(cfg: dict) -> float:
    """Agent-steps/s of one POGEMA env (runs inside the POGEMA venv; numpy only)."""
    import numpy as np
    from pogema import GridConfig, pogema_v0

    L, M, steps, repeats, warmup = cfg["L"], cfg["M"], cfg["steps"], cfg["repeats"], 10
    total = warmup + steps * repeats
    gc = GridConfig(
        size=L,
        density=cfg["density"],
        num_agents=M,
        obs_radius=4,
        max_episode_steps=total + 1,
        on_target="nothing",
        seed=cfg["seed"],
    )
    env = pogema_v0(grid_config=gc)
    env.reset(seed=cfg["seed"])
    actions = np.random.default_rng(cfg["seed"]).integers(0, 5, (total, M)).tolist()
    for t in range(warmup):
        env.step(actions[t])
    best = float("inf")
    t = warmup
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            env.step(actions[t])
            t += 1
        best = min(best, time.perf_counter() - t0)
    return M * steps / best


def run_pogema(L: int, M: int, density: float, steps: int, repeats: int, seed: int) -> float | None:
    if not VENV_PY.exists():
        print(f"[pogema] no venv at {VENV} (run with --setup-pogema); skipping", file=sys.stderr)
        return None
    cfg = {"L": L, "M": M, "density": density, "steps": steps, "repeats": repeats, "seed": seed}
    out = subprocess.run(
        [str(VENV_PY), str(Path(__file__).resolve()), "--pogema-worker", json.dumps(cfg)],
        check=True,
        capture_output=True,
        text=True,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    return float(json.loads(out.stdout.strip().splitlines()[-1]))


def setup_pogema() -> None:
    subprocess.run([sys.executable, "-m", "venv", str(VENV)], check=True)
    subprocess.run([str(VENV_PY), "-m", "pip", "install", "-q", "pogema==1.4.0"], check=True)


# ---------------------------------------------------------------------- maif side
def maif_bench(
    L: int, f: int, M: int, density: float, B: int, steps: int, repeats: int, seed: int, extra: bool
) -> dict[str, float]:
    import torch
    from torchrl.envs.utils import step_mdp

    from maif.envs import InstanceGenerator, MAiFEnv

    warmup = 5
    fns = ["step", "_step", "step+step_mdp"] if extra else ["step"]
    total = warmup + steps * repeats * len(fns)
    InstanceGenerator(L, f, M, density=density, seed=seed).sample(1)  # warm the code paths
    gen = InstanceGenerator(L, f, M, density=density, seed=seed)
    env = MAiFEnv(generator=gen, batch_size=[B], max_steps=total + 10)
    t0 = time.perf_counter()
    td = env.reset()
    reset_s = time.perf_counter() - t0
    g = torch.Generator().manual_seed(seed)
    dtype = env.action_spec["agents", "action"].dtype
    idx = torch.randint(0, 5, (total, B, M), generator=g)
    actions = torch.nn.functional.one_hot(idx, 5).to(dtype).unbind(0)

    def step(td):
        td.pop("next", None)  # a rollout steps a fresh tensordict, not one with a stale "next"
        env.step(td)
        return td

    def raw(td):
        env._step(td)
        return td

    table = {"step": step, "_step": raw, "step+step_mdp": lambda td: step_mdp(env.step(td))}
    t = 0
    for _ in range(warmup):
        td.set(("agents", "action"), actions[t])
        td = step(td)
        t += 1
    # blocks of the variants interleaved, so a change in the machine's load hits all alike
    best = dict.fromkeys(fns, float("inf"))
    for _ in range(repeats):
        for name in fns:
            fn = table[name]
            t0 = time.perf_counter()
            for _ in range(steps):
                td.set(("agents", "action"), actions[t])
                td = fn(td)
                t += 1
            best[name] = min(best[name], time.perf_counter() - t0)
    out = {name: B * M * steps / best[name] for name in fns}
    out["reset_s"] = reset_s
    return out


def machine() -> str:
    model = platform.processor() or "?"
    try:
        text = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        model = next(
            line.split(":", 1)[1].strip() for line in text.splitlines() if "Model name" in line
        )
    except (OSError, StopIteration):
        pass
    return f"{model}, nproc={os.cpu_count()}, load average {os.getloadavg()[0]:.2f} at start"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="few settings, short timing blocks")
    p.add_argument("--setup-pogema", action="store_true", help="create the POGEMA venv and exit")
    p.add_argument("--no-pogema", action="store_true", help="maif side only")
    p.add_argument("--steps", type=int, default=None, help="steps per timed block")
    p.add_argument("--repeats", type=int, default=None, help="timed blocks (best is reported)")
    p.add_argument("--threads", type=int, default=2, help="torch.set_num_threads")
    p.add_argument(
        "--batches", type=int, nargs="+", default=None, help="only these B (e.g. --batches 256)"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--pogema-worker", metavar="JSON", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.pogema_worker:
        print(json.dumps(pogema_worker(json.loads(args.pogema_worker))))
        return 0
    if args.setup_pogema:
        setup_pogema()
        return 0

    import torch

    torch.set_num_threads(args.threads)
    steps = args.steps or (20 if args.quick else 100)
    repeats = args.repeats or (2 if args.quick else 5)
    settings = QUICK_SETTINGS if args.quick else SETTINGS
    print(f"machine: {machine()}; torch {torch.__version__}, threads {args.threads}")
    print(f"timing: best of {repeats} blocks of {steps} steps (after 5 warm-up steps)\n")
    rows, notes = [], []
    for L, f, M, dens, batches in settings:
        batches = tuple(b for b in batches if args.batches is None or b in args.batches)
        if not batches:
            continue
        pog = None if args.no_pogema else run_pogema(L, M, dens, steps, repeats, args.seed)
        for B in batches:
            r = maif_bench(L, f, M, dens, B, steps, repeats, args.seed, extra=B == max(batches))
            ratio = f"{r['step'] / pog:.1f}x" if pog else "-"
            pog_s = f"{pog:,.0f}" if pog else "-"
            rows.append(
                f"| {L}x{L}, f={f}, M={M} | {B} | {r['step']:,.0f} | {r['reset_s'] * 1e3:.1f} "
                f"| {pog_s} | {ratio} |"
            )
            if "_step" in r:
                notes.append(
                    f"| {L}x{L}, M={M} | {B} | {r['_step']:,.0f} | {r['step']:,.0f} "
                    f"| {r['step+step_mdp']:,.0f} |"
                )
            print(f"  done {L}x{L} M={M} B={B}", file=sys.stderr)
    print(
        "| setting | B | maif `env.step` agent-steps/s | maif reset of B envs (ms) "
        "| POGEMA 1.4.0 agent-steps/s (1 env) | maif / POGEMA |"
    )
    print("|---|---:|---:|---:|---:|---:|")
    print("\n".join(rows))
    print("\nTorchRL wrapper cost (agent-steps/s):\n")
    print("| setting | B | raw `env._step` | `env.step` | `env.step` + `step_mdp` |")
    print("|---|---:|---:|---:|---:|")
    print("\n".join(notes))
    return 0


if __name__ == "__main__":
    sys.exit(main())
