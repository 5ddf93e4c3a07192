"""Learning curves of a ``maif train`` run, from its CSV logs, as one PNG.

``maif train ... logger.backend=csv`` (the default) writes one CSV per metric under
``OUT_DIR/logs/<experiment>/scalars/<namespace>/<metric>.csv`` (rows ``frames,value``). This
script plots the training success rate (behaviour policy), the greedy evaluation success rate,
the curriculum level, the loss terms and the exploration rate against env frames, and the
held-out sets of ``eval.instances`` (``eval/heldout/...``, nested one folder deeper) when the
run has them. Given several
run directories it compares them instead: one panel per metric of ``--metrics`` (default
:data:`COMPARE_METRICS`), one line per run, labelled by ``--labels`` or the directory names.

Usage::

    python benchmarks/learning_curves.py runs/default --out benchmarks/results/learning_curves.png
    python benchmarks/learning_curves.py runs/v2d runs/v2z runs/v2L --labels "zeta 1" "zeta 0.5" \
        "lr 1e-4" --out benchmarks/results/collapse.png
"""

from __future__ import annotations

import argparse
import csv
import fnmatch
import logging
from pathlib import Path

log = logging.getLogger("benchmarks.learning_curves")

#: One panel per entry; a key may be an ``fnmatch`` pattern. A panel whose keys match nothing
#: the run logged is left out.
PANELS = (
    ("success rate", ("train/success_rate", "eval/success_rate", "eval/heldout/success_rate")),
    ("held-out sets: success rate", ("eval/heldout/*/success_rate",)),
    ("curriculum level", ("train/level",)),
    ("loss", ("train/l_a", "train/l_b")),
    ("exploration / zeta", ("train/exploration", "train/zeta")),
    ("eval makespan / F_avg", ("eval/makespan", "eval/F_avg")),
    ("held-out makespan / F_avg", ("eval/heldout/makespan", "eval/heldout/F_avg")),
)
#: The metrics a comparison of several runs plots by default, one panel each.
COMPARE_METRICS = ("train/success_rate", "eval/success_rate", "train/l_a", "train/grad_norm")


def read_scalars(run_dir: str | Path) -> dict[str, tuple[list[float], list[float]]]:
    """``{"namespace/metric": (frames, values)}`` of every CSV scalar under a run directory
    (``namespace/group/metric`` for the nested ones, e.g. ``eval/heldout/v32_m30/success_rate``).

    Raises:
        ValueError: the directory holds no ``scalars/`` CSV files.
    """
    files = sorted(Path(run_dir).glob("logs/*/scalars/*/**/*.csv"))
    if not files:
        raise ValueError(f"no CSV scalars under {str(run_dir)!r}/logs/*/scalars/")
    out = {}
    for f in files:
        xs, ys = [], []
        with open(f, newline="") as fh:
            for row in csv.reader(fh):
                if len(row) == 2:
                    xs.append(float(row[0]))
                    ys.append(float(row[1]))
        scalars = next(p for p in f.parents if p.name == "scalars")
        out[f.relative_to(scalars).with_suffix("").as_posix()] = (xs, ys)
    return out


def _smooth(ys: list[float], k: int) -> list[float]:
    if k <= 1:
        return ys
    out, acc = [], 0.0
    for i, y in enumerate(ys):
        acc += y
        if i >= k:
            acc -= ys[i - k]
        out.append(acc / min(i + 1, k))
    return out


def _matching(scalars: dict, patterns: tuple[str, ...]) -> list[str]:
    """The logged keys of ``scalars`` that ``patterns`` (names or ``fnmatch`` patterns) match."""
    return [key for pattern in patterns for key in sorted(fnmatch.filter(scalars, pattern))]


def _save(fig, axes, out: str | Path) -> Path:
    """Label the shared x axis, write ``fig`` to ``out`` (PNG) and close it."""
    import matplotlib.pyplot as plt

    axes[-1].set_xlabel("env frames (one frame = one step of all agents of one env)")
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def plot(run_dir: str | Path, out: str | Path, smooth: int = 10) -> Path:
    """Write the learning-curve figure of ``run_dir`` to ``out`` (PNG); returns ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scalars = read_scalars(run_dir)
    panels = [(title, _matching(scalars, keys)) for title, keys in PANELS]
    panels = [(title, keys) for title, keys in panels if keys]
    if not panels:
        raise ValueError(f"{str(run_dir)!r} logged none of the plotted metrics: {sorted(scalars)}")
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 2.4 * len(panels)), sharex=True)
    axes = [axes] if len(panels) == 1 else list(axes)
    for ax, (title, keys) in zip(axes, panels, strict=True):
        for key in keys:
            xs, ys = scalars[key]
            k = 1 if key.startswith("eval/") or key == "train/level" else smooth
            ax.plot(xs, _smooth(ys, k), label=key)
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    return _save(fig, axes, out)


def plot_compare(
    run_dirs: list[str | Path],
    out: str | Path,
    metrics: tuple[str, ...] = COMPARE_METRICS,
    labels: list[str] | None = None,
    smooth: int = 10,
) -> Path:
    """Write one panel per metric with one line per run of ``run_dirs`` to ``out`` (PNG).

    Raises:
        ValueError: ``labels`` of another length than ``run_dirs``, or a metric that no run
            logged (naming it and the metrics there are).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = list(labels) if labels else [Path(d).name for d in run_dirs]
    if len(labels) != len(run_dirs):
        raise ValueError(f"{len(labels)} labels for {len(run_dirs)} run directories")
    runs = [read_scalars(d) for d in run_dirs]
    for m in metrics:
        if not any(m in r for r in runs):
            have = sorted(set().union(*runs))
            raise ValueError(f"no run logged {m!r}; the runs logged {', '.join(have)}")
    fig, axes = plt.subplots(len(metrics), 1, figsize=(8, 2.4 * len(metrics)), sharex=True)
    axes = [axes] if len(metrics) == 1 else list(axes)
    for ax, m in zip(axes, metrics, strict=True):
        k = 1 if m.startswith("eval/") else smooth
        for label, scalars in zip(labels, runs, strict=True):
            if m in scalars:
                xs, ys = scalars[m]
                ax.plot(xs, _smooth(ys, k), label=label)
        ax.set_title(m, fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    return _save(fig, axes, out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "run_dir", nargs="+", help="the out_dir of a maif train run (several: compare)"
    )
    parser.add_argument("--out", default="benchmarks/results/learning_curves.png")
    parser.add_argument("--smooth", type=int, default=10, help="moving-average window (points)")
    parser.add_argument("--metrics", nargs="+", default=list(COMPARE_METRICS), help="compared")
    parser.add_argument("--labels", nargs="+", default=None, help="one per run (compare)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if len(args.run_dir) == 1:
        out = plot(args.run_dir[0], args.out, args.smooth)
    else:
        out = plot_compare(args.run_dir, args.out, tuple(args.metrics), args.labels, args.smooth)
    log.info("wrote %s", out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
