"""Import of MovingAI benchmark files (``.map`` + ``.scen``) into instance sets (DESIGN §2).

``.map`` (https://movingai.com/benchmarks/formats.html)::

    type octile
    height 4
    width 5
    map
    ..@..
    .....

Passable: ``.``, ``G``, ``S``; obstacles: ``@``, ``O``, ``T``, ``W``.

``.scen`` (``version 1``): one agent per line, tab-separated
``bucket  map  map_width  map_height  start_x  start_y  goal_x  goal_y  optimal_length`` with
``x`` = column and ``y`` = row (lines split on tabs, or on any whitespace when a line has no
tab). maif stores cells as ``(row, col)``.

:func:`load_movingai` takes the first ``M`` agents of each scenario; their goals are the desired
formation (so ``F(0)`` is generally not 0, unlike the paper protocol).

Example:
    >>> import tempfile, pathlib
    >>> tmp = tempfile.TemporaryDirectory()  # removed with the test
    >>> d = pathlib.Path(tmp.name)
    >>> _ = (d / "m.map").write_text("type octile\\nheight 2\\nwidth 3\\nmap\\n..@\\n...\\n")
    >>> rows = ["version 1", "0 m.map 3 2 0 0 2 1 3", "0 m.map 3 2 1 0 1 1 1"]
    >>> _ = (d / "m.scen").write_text("\\n".join(rows) + "\\n")
    >>> td = load_movingai(d / "m.map", d / "m.scen", num_agents=2)
    >>> td["starts"].tolist(), td["goals"].tolist()
    ([[[0, 0], [0, 1]]], [[[1, 2], [1, 1]]])
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import torch
from tensordict import TensorDict

from maif.data.instances import validate_instances

__all__ = ["Scenario", "load_movingai", "read_map", "read_scen"]

logger = logging.getLogger(__name__)

_PASSABLE = frozenset(".GS")
_BLOCKED = frozenset("@OTW")


def read_map(path: str | Path) -> torch.Tensor:
    """Read a MovingAI ``.map`` file into ``grid [H, W]`` bool (``True`` = obstacle).

    Raises:
        ValueError: missing file, malformed header or rows (the message names the line), an
            unknown terrain character.

    Example:
        >>> import tempfile, pathlib
        >>> tmp = tempfile.TemporaryDirectory()  # removed with the test
        >>> p = pathlib.Path(tmp.name) / "a.map"
        >>> _ = p.write_text("type octile\\nheight 1\\nwidth 3\\nmap\\n.@T\\n")
        >>> read_map(p).tolist()
        [[False, True, True]]
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"map file {str(path)!r} does not exist")
    lines = path.read_text().splitlines()
    header: dict[str, str] = {}
    k = 0
    while k < len(lines):
        line = lines[k].strip()
        k += 1
        if not line:
            continue
        if line == "map":
            break
        key, _, value = line.partition(" ")
        if key not in ("type", "height", "width"):
            raise ValueError(f"{path}:{k}: unexpected header line {line!r} (type/height/width/map)")
        header[key] = value.strip()
    else:
        raise ValueError(f"{path}: no 'map' line after the header")
    for key in ("height", "width"):
        if key not in header:
            raise ValueError(f"{path}: header has no {key!r} line")
        if not header[key].isdigit() or int(header[key]) < 1:
            raise ValueError(f"{path}: {key} must be a positive integer, got {header[key]!r}")
    H, W = int(header["height"]), int(header["width"])
    rows = lines[k : k + H]
    if len(rows) < H:
        raise ValueError(f"{path}: header says height {H} but only {len(rows)} map rows follow")
    extra = [i for i, line in enumerate(lines[k + H :], start=k + H + 1) if line.strip()]
    if extra:
        raise ValueError(f"{path}:{extra[0]}: text after the {H} map rows")
    grid = torch.zeros(H, W, dtype=torch.bool)
    for r, row in enumerate(rows):
        lineno = k + r + 1
        row = row.rstrip("\r\n")
        if len(row) != W:
            raise ValueError(f"{path}:{lineno}: map row {r} has {len(row)} cells, width is {W}")
        bad = set(row) - _PASSABLE - _BLOCKED
        if bad:
            ch = next(c for c in row if c in bad)
            raise ValueError(
                f"{path}:{lineno}: unknown terrain {ch!r} at row {r}, col {row.index(ch)}"
            )
        grid[r] = torch.tensor([c in _BLOCKED for c in row], dtype=torch.bool)
    return grid


@dataclass
class Scenario:
    """The agents of one ``.scen`` file (``K`` lines), cells as ``(row, col)``.

    Attributes:
        buckets: ``[K]`` int64 bucket ids.
        map_names: ``K`` map names as written in the file.
        map_sizes: ``[K, 2]`` int64 ``(height, width)`` each line names.
        starts: ``[K, 2]`` int64.
        goals: ``[K, 2]`` int64.
        optimal: ``[K]`` float64 optimal single-agent (octile) lengths.
    """

    buckets: torch.Tensor
    map_names: list[str]
    map_sizes: torch.Tensor
    starts: torch.Tensor
    goals: torch.Tensor
    optimal: torch.Tensor

    def __len__(self) -> int:
        return len(self.map_names)


def read_scen(path: str | Path) -> Scenario:
    """Read a MovingAI ``version 1`` scenario file.

    Raises:
        ValueError: missing file, a missing or unknown version line, a line without 9 fields
            or with non-numeric ones (the message names the line).

    Example:
        >>> import tempfile, pathlib
        >>> tmp = tempfile.TemporaryDirectory()  # removed with the test
        >>> p = pathlib.Path(tmp.name) / "a.scen"
        >>> _ = p.write_text("version 1\\n3\\ta.map\\t8\\t4\\t5\\t1\\t7\\t2\\t3.41421356\\n")
        >>> s = read_scen(p)
        >>> s.starts.tolist(), s.goals.tolist(), s.map_sizes.tolist()  # (row, col); (H, W)
        ([[1, 5]], [[2, 7]], [[4, 8]])
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"scenario file {str(path)!r} does not exist")
    lines = path.read_text().splitlines()
    first = next((i for i, line in enumerate(lines) if line.strip()), None)
    if first is None:
        raise ValueError(f"{path}: empty scenario file")
    version = lines[first].split()
    if len(version) != 2 or version[0] != "version" or version[1] not in ("1", "1.0"):
        raise ValueError(f"{path}:{first + 1}: expected 'version 1', got {lines[first]!r}")
    buckets, names, sizes, starts, goals, optimal = [], [], [], [], [], []
    for lineno, line in enumerate(lines[first + 1 :], start=first + 2):
        if not line.strip():
            continue
        fields = line.split("\t") if "\t" in line else line.split()
        fields = [f.strip() for f in fields]
        if len(fields) != 9:
            raise ValueError(
                f"{path}:{lineno}: expected 9 fields (bucket map width height start_x start_y "
                f"goal_x goal_y optimal), got {len(fields)}"
            )
        try:
            b, w, h, sx, sy, gx, gy = (int(fields[i]) for i in (0, 2, 3, 4, 5, 6, 7))
            opt = float(fields[8])
        except ValueError:
            raise ValueError(f"{path}:{lineno}: non-numeric field in {line!r}") from None
        buckets.append(b)
        names.append(fields[1])
        sizes.append((h, w))
        starts.append((sy, sx))
        goals.append((gy, gx))
        optimal.append(opt)
    if not names:
        raise ValueError(f"{path}: no agents after the version line")
    return Scenario(
        buckets=torch.tensor(buckets, dtype=torch.int64),
        map_names=names,
        map_sizes=torch.tensor(sizes, dtype=torch.int64),
        starts=torch.tensor(starts, dtype=torch.int64),
        goals=torch.tensor(goals, dtype=torch.int64),
        optimal=torch.tensor(optimal, dtype=torch.float64),
    )


def load_movingai(
    map_path: str | Path,
    scen_paths: str | Path | Sequence[str | Path],
    num_agents: int,
    *,
    first_agent: int = 0,
    validate: bool = True,
) -> TensorDict:
    """Build an instance set from a map and one or several scenarios (one instance each).

    Instance ``n`` uses agents ``first_agent .. first_agent + M - 1`` of scenario ``n``: their
    starts, and their goals as the desired formation.

    Args:
        map_path: the ``.map`` file.
        scen_paths: a ``.scen`` file or a sequence of them (-> an instance set ``[N]``).
        num_agents: ``M``.
        first_agent: the first scenario line to use.
        validate: run :func:`maif.data.validate_instances` (distinct, free, reachable cells).

    Raises:
        ValueError: a malformed file, a scenario naming a different map size, a scenario with
            fewer than ``first_agent + M`` agents, or an invalid instance.
    """
    if num_agents < 1:
        raise ValueError(f"num_agents must be >= 1, got {num_agents}")
    if first_agent < 0:
        raise ValueError(f"first_agent must be >= 0, got {first_agent}")
    grid = read_map(map_path)
    H, W = grid.shape
    if isinstance(scen_paths, (str, Path)):
        scen_paths = [scen_paths]
    if len(scen_paths) == 0:
        raise ValueError("load_movingai needs at least one scenario file")
    lo, hi = first_agent, first_agent + num_agents
    starts, goals = [], []
    for sp in scen_paths:
        scen = read_scen(sp)
        if len(scen) < hi:
            raise ValueError(
                f"{sp}: {len(scen)} agents, fewer than the {hi} needed for agents {lo}..{hi - 1}"
            )
        sizes = scen.map_sizes[lo:hi]
        wrong = ((sizes[:, 0] != H) | (sizes[:, 1] != W)).nonzero()
        if len(wrong):
            j = int(wrong[0]) + lo
            h, w = scen.map_sizes[j].tolist()
            raise ValueError(
                f"{sp}: agent {j} names a {h}x{w} (height x width) map, but "
                f"{Path(map_path).name} is {H}x{W}"
            )
        names = {Path(n).name for n in scen.map_names[lo:hi]}
        if names != {Path(map_path).name}:
            logger.warning("%s names the maps %s, loading %s", sp, sorted(names), map_path)
        starts.append(scen.starts[lo:hi])
        goals.append(scen.goals[lo:hi])
    N = len(starts)
    td = TensorDict(
        {
            "grid": grid.expand(N, H, W).clone(),
            "starts": torch.stack(starts),
            "goals": torch.stack(goals),
        },
        batch_size=[N],
    )
    if validate:
        try:
            validate_instances(td)
        except ValueError as err:
            raise ValueError(f"MovingAI import of {map_path}: {err}") from err
    return td
