"""Markdown table of an ablation: solution sets of ``maif evaluate`` side by side.

Each row is a name and a directory: a ``maif train`` run directory (its ``checkpoints/last.pt``
gives frames and updates) holding one solution set per evaluated preference
(``eval_p0.5/``, ``eval_p0.8/``, as ``maif evaluate ... out=RUN/eval_pLAM`` writes them), or a
directory of such solution sets for a row without training (the shipped model, a planner). For
every preference: success rate, MIX(0.5) and F_avg (means over the successful instances) with
95 % bootstrap intervals (``maif.metrics.bootstrap_ci``), and the paired MIX(0.5) difference to
the first row over the instances both solved, so a reader can tell a lever's effect from noise.

Usage::

    python3 benchmarks/ablation_table.py --prefs 0.5 0.8 \\
        shipped=runs/abl2/shipped control=runs/abl2/control kappa04=runs/abl2/kappa04

Example:
    >>> paired_gap([1, 1, 0], [10.0, 12.0, 0.0], [1, 1, 1], [9.0, 13.0, 5.0])[0]
    0.0
"""

from __future__ import annotations

import argparse
import csv
import logging
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "src"))

from maif.metrics import bootstrap_ci, paired_differences  # noqa: E402

log = logging.getLogger("ablation_table")


def read_rows(solutions: Path) -> tuple[list[int], dict[str, list[float]]]:
    """``(success per instance, column -> values per instance)`` of a solution set's metrics.csv."""
    path = solutions / "metrics.csv"
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist: evaluate the row first (maif evaluate)")
    with open(path) as f:
        rows = list(csv.DictReader(f))
    success = [int(float(r["success"])) for r in rows]
    return success, {k: [float(r[k]) for r in rows] for k in ("makespan", "F_avg", "MIX(0.5)")}


def fmt(ci, digits: int = 2) -> str:
    """``mean [lo, hi]`` or ``-``."""
    if ci is None:
        return "-"
    mean, lo, hi = ci
    return f"{mean:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def paired_gap(success_a, values_a, success_b, values_b):
    """Mean of ``b - a`` and its bootstrap interval over the instances both solved."""
    return bootstrap_ci(paired_differences(success_b, values_b, success_a, values_a))


def counters(run: Path) -> str:
    """``frames / updates`` of a run directory's last checkpoint (``-`` without one)."""
    ckpt = run / "checkpoints" / "last.pt"
    if not ckpt.is_file():
        return "-"
    import torch

    state = torch.load(ckpt, map_location="cpu", weights_only=True)
    c = state["counters"]
    return f"{c['frames']:,} / {c['updates']:,}"


def table(rows: list[tuple[str, Path]], prefs: list[str]) -> str:
    """The markdown table of ``rows`` (name, directory) at the preferences ``prefs``."""
    head = ["row", "frames / updates"]
    for p in prefs:
        head += [f"success, pref {p}", f"MIX(0.5), pref {p}", f"F_avg, pref {p}", "dMIX vs row 1"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    base: dict[str, tuple] = {}
    for i, (name, run) in enumerate(rows):
        cells = [name, counters(run)]
        for p in prefs:
            success, cols = read_rows(run / f"eval_p{p}")
            solved = [k for k, s in enumerate(success) if s]
            cells.append(fmt(bootstrap_ci([float(s) for s in success])))
            for key in ("MIX(0.5)", "F_avg"):
                cells.append(fmt(bootstrap_ci([cols[key][k] for k in solved]), 1))
            if i == 0:
                base[p] = (success, cols["MIX(0.5)"])
                cells.append("-")
            else:
                cells.append(fmt(paired_gap(*base[p], success, cols["MIX(0.5)"]), 1))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("rows", nargs="+", help="NAME=DIR, the first row is the reference")
    parser.add_argument("--prefs", nargs="+", default=["0.5", "0.8"])
    parser.add_argument("--out", type=Path, help="also write the table to this file")
    args = parser.parse_args(argv)
    rows = []
    for item in args.rows:
        name, sep, path = item.partition("=")
        if not sep:
            parser.error(f"rows are NAME=DIR, got {item!r}")
        rows.append((name, Path(path)))
    text = table(rows, args.prefs)
    sys.stdout.write(text + "\n")
    if args.out:
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
