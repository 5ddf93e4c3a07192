"""Two checkpoints' rows of ``paper_tables.py --json`` side by side, paired per instance.

``paper_tables.py`` writes every row's per-instance results (``--json``); run it once per
checkpoint on the same instance sets and this script matches their MFC-EQ rows (same group,
setting, preference or ``mix_lambda``, shield) and reports, per row, both success rates, the
instances only one of them solves, and the paired ``MIX(lam)`` difference (new - old) over the
instances both solve with its 95 % bootstrap interval
(:func:`maif.metrics.paired_differences`, :func:`maif.metrics.bootstrap_ci`). A row's own mean
averages over its own successes, so at different success rates two rows' means compare unlike
sets; the paired column does not.

Usage::

    git show HEAD~1:benchmarks/results/full/raw_t123.json > /tmp/old.json
    python3 benchmarks/compare_models.py /tmp/old.json benchmarks/results/full/raw_t123.json

Example:
    >>> row = lambda s, m: {"success": s, "MIX(0.5)": m}
    >>> old = {"rows": [row(1, 40.0), row(1, 30.0), row(0, float("nan"))]}
    >>> new = {"rows": [row(1, 38.0), row(0, float("nan")), row(1, 50.0)]}
    >>> r = compare_rows(old, new, "MIX(0.5)")
    >>> r["only_old"], r["only_new"], r["paired"][0], r["n_paired"]
    (1, 1, -2.0, 1)
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "src"))

log = logging.getLogger("compare_models")


def row_key(record: dict) -> tuple:
    """What makes two MFC-EQ rows comparable: group, setting, row kind, preference rule.

    ``paper_tables.py`` names a row's setting (``key``, e.g. ``"(32, 10)"``) and kind (``row``:
    ``mfceq`` or ``mfceq_shield``); the setting dict and the solver options decide otherwise.
    """
    setting = record.get("key") or json.dumps(record["setting"], sort_keys=True)
    options = json.dumps(record.get("solver_options") or {}, sort_keys=True)
    kind = record.get("row", "mfceq")
    return (record["group"], setting, kind, record.get("option") or "preference",
            record["param"], options)  # fmt: skip


def label(record: dict) -> str:
    """A short name of a row: ``table2 (32, 20) mfceq_shield mix_lambda=0.5``."""
    setting = record.get("key")
    if setting is None:
        s = record["setting"]
        setting = f"{s['map_size']}x{s['map_size']} M={s['num_agents']}"
    option = record.get("option") or "preference"
    return f"{record['group']} {setting} {record.get('row', 'mfceq')} {option}={record['param']}"


def compare_rows(old: dict, new: dict, metric: str) -> dict:
    """Success counts and the paired ``metric`` difference (new - old) of two rows."""
    from maif.metrics import bootstrap_ci, paired_differences

    a, b = old["rows"], new["rows"]
    if len(a) != len(b):
        raise ValueError(f"rows of different instance sets: {len(a)} vs {len(b)} instances")
    sa = [bool(r["success"]) for r in a]
    sb = [bool(r["success"]) for r in b]
    diffs = paired_differences(sb, [r[metric] for r in b], sa, [r[metric] for r in a])
    return {
        "n": len(a),
        "success_old": sum(sa) / len(a),
        "success_new": sum(sb) / len(b),
        "only_old": sum(x and not y for x, y in zip(sa, sb, strict=True)),
        "only_new": sum(y and not x for x, y in zip(sa, sb, strict=True)),
        "paired": bootstrap_ci(diffs) if diffs else None,
        "n_paired": len(diffs),
    }


def _load(path: Path) -> dict:
    records = json.loads(path.read_text())
    out = {}
    for r in records:
        if r["solver"] != "mfceq":
            continue
        k = row_key(r)
        if k in out:
            raise ValueError(f"{path}: two MFC-EQ rows named {label(r)!r}")
        out[k] = r
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("old", type=Path, help="paper_tables.py --json of the old checkpoint")
    p.add_argument("new", type=Path, help="... of the new checkpoint (same instance sets)")
    p.add_argument("--metric", default="MIX(0.5)", help="per-instance column to pair")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    old, new = _load(args.old), _load(args.new)
    common = [k for k in new if k in old]
    if not common:
        p.error(f"no MFC-EQ row of {args.new} matches one of {args.old}")
    for k in sorted(set(old) ^ set(new)):
        log.warning("row only in one file, left out: %s", label({**old, **new}[k]))
    m = args.metric
    log.info(
        "| row | success old | success new | solved by old only / new only | paired %s new - old"
        " (n) |",
        m,
    )
    log.info("|---|---|---|---|---|")
    for k in common:
        r = compare_rows(old[k], new[k], m)
        pair = "-"
        if r["paired"] is not None:
            mean, lo, hi = r["paired"]
            pair = f"{mean:+.2f} [{lo:+.2f}, {hi:+.2f}] ({r['n_paired']})"
        log.info(
            "| %s | %.2f | %.2f | %d / %d | %s |",
            label(new[k]),
            r["success_old"],
            r["success_new"],
            r["only_old"],
            r["only_new"],
            pair,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
