"""Solution sets (DESIGN §2): build, validate, save and load.

A solution set is a ``TensorDict`` with batch ``[N]``: ``paths [N, M, T+1, 2] int64``
(positions at ``t = 0..T``, each instance padded by repeating its last cell up to the longest),
``success [N] bool``, ``makespan [N] int64`` (``-1`` on failure) and ``runtime_s [N] float64``.
The directory also holds ``metrics.csv`` (one row per instance: ``success, makespan, F_avg,
MIX(0.1)..MIX(0.9), runtime_s``; failures have ``nan`` metrics) and ``summary.json`` (means over
the successful instances plus the success rate).

Example:
    >>> import tempfile, numpy as np
    >>> from maif.data.solutions import make_solution_set, save_solutions, load_solutions
    >>> td = make_solution_set([np.zeros((1, 1, 2), dtype=np.int64), None], num_agents=1,
    ...                        makespan=[0, -1], runtime_s=[0.1, 0.2])
    >>> rows = [{"success": 1.0, "makespan": 0.0, "F_avg": 0.0, "runtime_s": 0.1},
    ...         {"success": 0.0, "runtime_s": 0.2}]
    >>> tmp = tempfile.TemporaryDirectory()  # removed with the test
    >>> d = tmp.name
    >>> _ = save_solutions(td, d, rows)
    >>> sol, rows2, summary = load_solutions(d)
    >>> sol["success"].tolist(), summary["success_rate"]
    ([True, False], 0.5)
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from maif.data.output import prepare_output_dir
from maif.metrics import MIX_LAMBDAS

__all__ = [
    "METRIC_COLUMNS",
    "make_solution_set",
    "validate_solution_set",
    "summarize",
    "save_solutions",
    "write_solution_files",
    "load_solutions",
]

#: Columns of ``metrics.csv`` in order.
METRIC_COLUMNS: tuple[str, ...] = (
    "success",
    "makespan",
    "F_avg",
    *(f"MIX({lam:g})" for lam in MIX_LAMBDAS),
    "runtime_s",
)

_KEYS = {
    "paths": torch.int64,
    "success": torch.bool,
    "makespan": torch.int64,
    "runtime_s": torch.float64,
}


def make_solution_set(
    paths: Sequence[np.ndarray | torch.Tensor | None],
    num_agents: int,
    makespan: Sequence[int],
    runtime_s: Sequence[float],
    starts: torch.Tensor | None = None,
) -> TensorDict:
    """Stack per-instance paths (``[M, T_n+1, 2]`` or ``None`` on failure) into a set.

    A failed instance's paths are its start cells (from ``starts [N, M, 2]`` when given, zeros
    otherwise) held for every step; ``success`` is ``paths is not None and makespan >= 0``.
    """
    N = len(paths)
    if len(makespan) != N or len(runtime_s) != N:
        raise ValueError(f"got {N} paths, {len(makespan)} makespans and {len(runtime_s)} runtimes")
    T1 = max([int(p.shape[1]) for p in paths if p is not None] or [1])
    out = torch.zeros(N, num_agents, T1, 2, dtype=torch.int64)
    success = torch.zeros(N, dtype=torch.bool)
    for n, p in enumerate(paths):
        if p is None:
            if starts is not None:
                out[n] = starts[n][:, None]
            continue
        p = torch.as_tensor(np.asarray(p), dtype=torch.int64)
        if p.ndim != 3 or p.shape[0] != num_agents or p.shape[2] != 2:
            raise ValueError(
                f"instance {n}: paths must be [M={num_agents}, T+1, 2], got {tuple(p.shape)}"
            )
        out[n, :, : p.shape[1]] = p
        out[n, :, p.shape[1] :] = p[:, -1:]
        success[n] = int(makespan[n]) >= 0
    ms = torch.as_tensor([int(m) for m in makespan], dtype=torch.int64)
    ms = torch.where(success, ms, torch.full_like(ms, -1))
    td = TensorDict(
        {
            "paths": out,
            "success": success,
            "makespan": ms,
            "runtime_s": torch.as_tensor(list(runtime_s), dtype=torch.float64),
        },
        batch_size=[N],
    )
    validate_solution_set(td)
    return td


def validate_solution_set(td: TensorDict) -> None:
    """Raise ``ValueError`` naming the first problem of a solution set's structure."""
    missing = [k for k in _KEYS if k not in td.keys()]
    if missing:
        raise ValueError(f"solution set is missing the keys {missing}")
    for key, dtype in _KEYS.items():
        if td.get(key).dtype != dtype:
            raise ValueError(f"solution key {key!r} must be {dtype}, got {td.get(key).dtype}")
    if td.batch_dims != 1:
        raise ValueError(f"solution set must have batch [N], got {tuple(td.batch_size)}")
    p = td["paths"]
    if p.ndim != 4 or p.shape[-1] != 2:
        raise ValueError(f"paths must be [N, M, T+1, 2], got {tuple(p.shape)}")
    ms, ok = td["makespan"], td["success"]
    if ((ms < 0) & ok).any():
        raise ValueError("a successful instance has a negative makespan")
    if ((ms != -1) & ~ok).any():
        raise ValueError("a failed instance must have makespan -1")
    if (ms >= p.shape[2]).any():
        raise ValueError(f"a makespan is beyond the {p.shape[2]} path steps")


def summarize(rows: Sequence[dict]) -> dict:
    """Means over the successful rows plus the success rate (and mean runtime over all)."""
    n = len(rows)
    ok = [r for r in rows if float(r.get("success", 0.0)) > 0.5]
    out: dict = {
        "num_instances": n,
        "num_success": len(ok),
        "success_rate": (len(ok) / n) if n else 0.0,
        "means_over": "successful instances",
    }
    for col in METRIC_COLUMNS[1:]:
        vals = [float(r[col]) for r in ok if col in r and not math.isnan(float(r[col]))]
        out[col] = (sum(vals) / len(vals)) if vals else None
    out["runtime_s_all"] = sum(float(r.get("runtime_s", 0.0)) for r in rows) / n if n else None
    return out


def _fmt(col: str, v) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "nan"
    return str(int(float(v))) if col == "success" else repr(float(v))


def _row(r: dict) -> dict:
    return {col: _fmt(col, r.get(col, float("nan"))) for col in METRIC_COLUMNS}


def write_solution_files(
    td: TensorDict, directory: str | Path, metrics_rows: Sequence[dict], extra: dict | None = None
) -> Path:
    """Write a solution set's files into an existing (staging) directory, not atomically.

    ``td.memmap(directory)``, ``metrics.csv`` and ``summary.json`` (:func:`summarize` plus the
    ``extra`` entries). :func:`save_solutions` calls it on a staging directory that it then
    renames into place; use that unless you manage the staging yourself
    (:func:`maif.data.output.prepare_output_dir`).
    """
    validate_solution_set(td)
    if len(metrics_rows) != td.batch_size[0]:
        raise ValueError(f"{len(metrics_rows)} metric rows for {td.batch_size[0]} instances")
    path = Path(directory)
    td.memmap(path, copy_existing=True)
    with open(path / "metrics.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(METRIC_COLUMNS))
        w.writeheader()
        for r in metrics_rows:
            w.writerow(_row(r))
    summary = summarize(metrics_rows)
    summary.update(extra or {})
    with open(path / "summary.json", "w") as fh:
        json.dump(summary, fh, indent=2)
    return path


def save_solutions(
    td: TensorDict,
    path: str | Path,
    metrics_rows: Sequence[dict],
    overwrite: bool = False,
    extra: dict | None = None,
) -> Path:
    """Write a solution set atomically: ``td.memmap`` plus ``metrics.csv`` and ``summary.json``.

    The files are written into a temporary sibling directory that replaces ``path`` only once
    all of them are complete, so a crash leaves the previous directory intact and a reader
    never sees new paths next to old metrics.

    Args:
        td: the solution set (see :func:`make_solution_set`).
        path: output directory (created).
        metrics_rows: one dict per instance with the :data:`METRIC_COLUMNS` (missing = ``nan``).
        overwrite: replace an existing non-empty ``path`` (otherwise ``ValueError``).
        extra: more entries for ``summary.json`` (e.g. the solver name).
    """
    validate_solution_set(td)
    if len(metrics_rows) != td.batch_size[0]:
        raise ValueError(f"{len(metrics_rows)} metric rows for {td.batch_size[0]} instances")
    with prepare_output_dir(path, overwrite=overwrite, overwrite_hint="overwrite=True") as out:
        write_solution_files(td, out.tmp, metrics_rows, extra)
        return out.commit()


def load_solutions(path: str | Path) -> tuple[TensorDict, list[dict], dict]:
    """Load ``(solution set, metric rows, summary)`` written by :func:`save_solutions`.

    Raises:
        ValueError: a missing directory or file, an unreadable memmap (a file whose byte size
            differs from ``meta.json``), a bad structure, or a ``metrics.csv`` whose columns
            or row count do not match. The files are opened read-only and never modified.
    """
    path = Path(path)
    if not path.is_dir():
        raise ValueError(f"solution set directory {str(path)!r} does not exist")
    for name in ("meta.json", "metrics.csv", "summary.json"):
        if not (path / name).exists():
            raise ValueError(f"solution set {str(path)!r} has no {name}")
    from maif.data.memmap import read_memmap

    try:
        td = read_memmap(path)  # read-only, every file's size checked against meta.json
    except ValueError as err:
        raise ValueError(f"solution set {str(path)!r} is unreadable: {err}") from None
    try:
        validate_solution_set(td)
    except ValueError as err:
        raise ValueError(f"solution set {str(path)!r}: {err}") from err
    with open(path / "metrics.csv", newline="") as fh:
        reader = csv.DictReader(fh)
        if tuple(reader.fieldnames or ()) != METRIC_COLUMNS:
            raise ValueError(
                f"{str(path)!r}: metrics.csv columns {reader.fieldnames} are not "
                f"{list(METRIC_COLUMNS)}"
            )
        rows = [{k: float(v) for k, v in r.items()} for r in reader]
    if len(rows) != td.batch_size[0]:
        raise ValueError(
            f"{str(path)!r}: metrics.csv has {len(rows)} rows for {td.batch_size[0]} instances"
        )
    try:
        with open(path / "summary.json") as fh:
            summary = json.load(fh)
    except json.JSONDecodeError as err:
        raise ValueError(f"{str(path)!r}: summary.json is not JSON: {err}") from err
    return td, rows, summary
