"""The checks of ``benchmarks/gpu_check.sh`` (run that script; this is its Python part).

    python3 benchmarks/gpu_check.py --out DIR [--cpu] [--train-seconds 300]

1. versions and the device it runs on, and whether torchrl's compiled ops load on this torch
   (its C++ extension is built for one torch release; without it prioritized replay fails);
2. ``MAiFEnv(backend="torch")`` on the device vs the numba CPU backend: identical episodes
   (every key of every step) on 32 instances under the same random actions;
3. env throughput on the device at B = 256 / 1,024 / 4,096 (48x48, 16 agents);
4. learner updates/s at the paper's batch (192 transitions x 16 agents, the ``paper`` model) in
   fp32 and bf16;
5. ``maif train experiment=paper`` for ``--train-seconds``: a checkpoint is written and the
   logged losses are finite.

``--cpu`` runs everything on the CPU with tiny sizes (CI runs it so the script never rots).
Writes ``DIR/gpu_check.md`` and exits non-zero when a check fails.
"""

from __future__ import annotations

import argparse
import csv
import importlib.metadata
import math
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import torch

SIZES = {
    "gpu": dict(
        eq_instances=32, eq_map=32, eq_agents=10, eq_steps=64,
        thr_batches=(256, 1024, 4096), thr_map=48, thr_agents=16, thr_steps=50,
        batch=192, agents=16, updates=10, experiment="paper",
    ),
    "cpu": dict(
        eq_instances=4, eq_map=12, eq_agents=3, eq_steps=8,
        thr_batches=(4, 16), thr_map=12, thr_agents=3, thr_steps=5,
        batch=8, agents=3, updates=1, experiment="smoke",
    ),
}  # fmt: skip


def versions() -> list[str]:
    rows = [f"python {platform.python_version()} on {platform.platform()}"]
    for pkg in ("torch", "torchrl", "tensordict", "numba", "hydra-core", "omegaconf", "numpy"):
        try:
            rows.append(f"{pkg} {importlib.metadata.version(pkg)}")
        except importlib.metadata.PackageNotFoundError:
            rows.append(f"{pkg}: not installed")
    if torch.cuda.is_available():
        p = torch.cuda.get_device_properties(0)
        rows.append(
            f"CUDA {torch.version.cuda}, {torch.cuda.device_count()} x {p.name} "
            f"({p.total_memory / 2**30:.0f} GiB), bf16 {torch.cuda.is_bf16_supported()}"
        )
    else:
        rows.append("CUDA: not available")
    return rows


def compiled_ops() -> tuple[bool, str]:
    """torchrl's C++ extension (the segment trees of prioritized replay) on this torch."""
    import torchrl

    try:
        import torchrl._torchrl  # noqa: F401
    except ImportError as err:
        return False, (
            f"torchrl {torchrl.__version__}'s compiled ops do not load on torch "
            f"{torch.__version__} ({str(err)[:160]}...): buffer.prioritized=true fails here. "
            "Carry a torchrl built for this torch (benchmarks/prepare_gpu_wheels.sh VERSION "
            "TENSORDICT_VERSION; for torch 2.11: 0.13.3 0.13.0)"
        )
    from tensordict import TensorDict
    from torchrl.data import LazyTensorStorage, TensorDictPrioritizedReplayBuffer

    rb = TensorDictPrioritizedReplayBuffer(
        alpha=0.6, beta=0.4, storage=LazyTensorStorage(64), batch_size=8
    )
    rb.extend(TensorDict(x=torch.arange(64.0), batch_size=[64]))
    sample = rb.sample()
    sample["td_error"] = torch.rand(8)
    rb.update_tensordict_priority(sample)
    return True, f"torchrl {torchrl.__version__}: loaded; a prioritized buffer samples and updates"


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


def env_equivalence(device, s) -> tuple[bool, str]:
    """Step the torch backend on ``device`` and numba on CPU with the same actions."""
    from torchrl.envs.utils import step_mdp

    from maif.envs import InstanceGenerator, MAiFEnv

    try:
        import numba  # noqa: F401

        backend, note = "numba", "numba CPU backend"
    except ImportError:  # .whl/ carries no numba by default (its llvmlite is ~55 MB)
        backend = "torch"
        note = (
            "numba is not installed here: the reference is the torch backend on CPU "
            "(tests/envs check torch == numba on CPU)"
        )
    insts = InstanceGenerator(s["eq_map"], 3, s["eq_agents"], seed=0).sample(s["eq_instances"])
    N, T = s["eq_instances"], s["eq_steps"]
    ref = MAiFEnv(instances=insts, batch_size=[N], backend=backend, max_steps=T + 1)
    dut = MAiFEnv(instances=insts, batch_size=[N], backend="torch", device=device, max_steps=T + 1)
    torch.manual_seed(0)
    a, b = ref.reset(), dut.reset()
    for t in range(T + 1):
        bad = _differences(a, b.cpu())
        if bad:
            return False, f"step {t}: keys differ: {bad} (reference: {note})"
        if t == T:
            break
        action = ref.full_action_spec.rand()  # one-hot or categorical, whatever the env takes
        a = ref.step(a.update(action))
        b = dut.step(b.update(action.to(device)))
        a, b = step_mdp(a, keep_other=True), step_mdp(b, keep_other=True)
    return True, f"{N} instances x {T} steps, every key identical (reference: {note})"


def _differences(a, b) -> list[str]:
    bad = []
    for key in a.keys(True, True):
        x, y = a.get(key), b.get(key, None)
        if y is None or x.shape != y.shape:
            bad.append(str(key))
        elif x.is_floating_point():
            if not torch.allclose(x, y, atol=1e-5, rtol=1e-5):
                bad.append(str(key))
        elif not torch.equal(x, y):
            bad.append(str(key))
    return bad


def env_throughput(device, s) -> list[tuple[int, float]]:
    from torchrl.envs.utils import step_mdp

    from maif.envs import InstanceGenerator, MAiFEnv

    out = []
    for B in s["thr_batches"]:
        gen = InstanceGenerator(s["thr_map"], 9 if s["thr_map"] >= 32 else 3, s["thr_agents"])
        env = MAiFEnv(
            generator=gen, batch_size=[B], device=device, backend="torch", max_steps=10_000
        )
        td = env.reset()
        actions = [env.full_action_spec.rand() for _ in range(s["thr_steps"])]
        td = step_mdp(env.step(td.update(actions[0])))  # warm-up
        _sync(device)
        t = time.perf_counter()
        for act in actions:  # the collector's loop: step, then move "next" to the root
            td = step_mdp(env.step(td.update(act)))
        _sync(device)
        out.append((B, B * s["thr_agents"] * s["thr_steps"] / (time.perf_counter() - t)))
    return out


def learner_rate(device, s, precision: str) -> float:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import train_throughput as tt

    from maif.trainers import builders, load_config

    cfg = load_config([f"experiment={s['experiment']}", f"device={device.type}"])
    data = tt.make_batch(cfg, s["batch"], s["agents"], 48 if s["agents"] > 10 else 12)
    data = data.to(device)
    value = builders.make_value_network(cfg.model, cfg.env.fov, precision, device=str(device))
    loss = builders.make_loss(value, cfg.loss).to(device)
    opt = builders.make_optimizer(loss, cfg.optim)
    target = builders.make_target_updater(loss, cfg.loss)

    def step():
        out = loss(data)
        (out["loss_a"] + out["loss_b"]).backward()
        opt.step()
        opt.zero_grad(set_to_none=True)
        target.step()
        return out

    for _ in range(2):
        out = step()
    if not math.isfinite(float(out["loss_a"].detach())):
        raise RuntimeError(f"non-finite loss in {precision}")
    _sync(device)
    t = time.perf_counter()
    for _ in range(s["updates"]):
        step()
    _sync(device)
    return s["updates"] / (time.perf_counter() - t)


def train_run(out_dir: Path, device, s, seconds: int) -> tuple[bool, str]:
    run_dir = out_dir / "train_run"
    args = [
        sys.executable, "-m", "maif.cli", "train", f"experiment={s['experiment']}",
        f"out_dir={run_dir}", f"device={device.type}", "progress=false", "checkpoint_every=1",
    ]  # fmt: skip
    if device.type == "cpu":
        args += ["collector.num_collectors=1", "collector.total_frames=64", "eval.every=0"]
    t = time.perf_counter()
    try:
        proc = subprocess.run(args, capture_output=True, text=True, timeout=seconds)
        note = f"finished in {time.perf_counter() - t:.0f} s (rc {proc.returncode})"
        if proc.returncode != 0:
            return False, note + ": " + proc.stderr[-2000:]
    except subprocess.TimeoutExpired:
        note = f"stopped after {seconds} s (as planned)"
    ckpt = run_dir / "checkpoints" / "last.pt"
    if not ckpt.is_file():
        return False, note + f"; no checkpoint at {ckpt}"
    losses = []
    for f in run_dir.glob("logs/**/train/loss.csv"):
        with open(f) as fh:
            losses += [float(row[-1]) for row in csv.reader(fh) if row]
    if not losses:
        return False, note + "; no train/loss logged"
    if not all(math.isfinite(v) for v in losses):
        return False, note + f"; non-finite losses among {len(losses)}"
    last = losses[-1]
    return True, note + f"; checkpoint {ckpt.name}, {len(losses)} finite losses (last {last:.4g})"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", type=Path, default=Path(os.environ.get("OUT", "gpu_check_out")))
    p.add_argument("--cpu", action="store_true", help="run on the CPU with tiny sizes")
    p.add_argument("--train-seconds", type=int, default=None)
    a = p.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    s = SIZES["cpu" if a.cpu else "gpu"]
    if not a.cpu and not torch.cuda.is_available():
        print("no CUDA device: run with --cpu for the tiny CPU check", file=sys.stderr)
        return 2
    device = torch.device("cpu" if a.cpu else "cuda")
    seconds = a.train_seconds or (120 if a.cpu else 300)
    lines = ["# maif GPU check" + (" (--cpu, tiny sizes)" if a.cpu else ""), ""]
    lines += ["Runs on: " + (f"{device}" if a.cpu else torch.cuda.get_device_name(0)), ""]
    lines += [f"- {v}" for v in versions()] + [""]
    ok_all = True

    def section(title: str, fn):
        nonlocal ok_all
        t = time.perf_counter()
        try:
            ok, body = fn()
        except Exception as err:  # a check that crashes is a failed check, reported
            ok, body = False, f"crashed: {type(err).__name__}: {err}"
        ok_all &= ok
        lines.extend(
            [f"## {title}: {'ok' if ok else 'FAILED'} ({time.perf_counter() - t:.0f} s)", ""]
        )
        lines.extend([body, ""])
        print("\n".join(lines[-4:]), flush=True)

    section("torchrl's compiled ops", compiled_ops)
    section("torch backend on the device vs numba on CPU", lambda: env_equivalence(device, s))

    def thr():
        rows = env_throughput(device, s)
        table = "| B | agent-steps/s |\n|---|---|\n" + "\n".join(
            f"| {B} | {r:,.0f} |" for B, r in rows
        )
        return True, f"{s['thr_map']}x{s['thr_map']}, {s['thr_agents']} agents\n\n{table}"

    section("env throughput (backend torch)", thr)

    def learner():
        r32, r16 = learner_rate(device, s, "fp32"), learner_rate(device, s, "bf16")
        return True, (
            f"batch {s['batch']} x {s['agents']} agents, experiment={s['experiment']} model: "
            f"fp32 {r32:.2f} updates/s, bf16 {r16:.2f} updates/s ({r16 / r32:.2f}x)"
        )

    section("learner updates/s", learner)
    section(
        f"maif train experiment={s['experiment']}", lambda: train_run(a.out, device, s, seconds)
    )
    (a.out / "gpu_check.md").write_text("\n".join(lines))
    print(f"wrote {a.out / 'gpu_check.md'}")
    return 0 if ok_all else 1


if __name__ == "__main__":
    sys.exit(main())
