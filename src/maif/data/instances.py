"""Instance sets (DESIGN §2): build, validate, save and load.

An instance set is a ``TensorDict`` with batch ``[N]``: ``grid [N, H, W] bool``,
``starts [N, M, 2] int64``, ``goals [N, M, 2] int64`` and, for dynamic formations,
``goals_switch [N, M, 2] int64`` with ``switch_step [N] int64``. It is saved with
``td.memmap(dir)``, so other tools can read it with ``TensorDict.load_memmap(dir)`` without
maif; :func:`load_instances` reads it read-only, every file's size checked against
``meta.json`` first (:func:`maif.data.memmap.read_memmap`).

Example:
    >>> import tempfile
    >>> from maif.envs.grid import parse_map
    >>> from maif.data import make_instance_set, save_instances, load_instances
    >>> td = make_instance_set(**parse_map("a.A\\n..."))
    >>> tmp = tempfile.TemporaryDirectory()  # removed with the test
    >>> d = tmp.name
    >>> _ = save_instances(td, d)
    >>> load_instances(d)["goals"].tolist()
    [[[0, 2]]]
"""

from __future__ import annotations

from pathlib import Path

import torch
from tensordict import TensorDict

from maif.data.memmap import read_memmap

__all__ = ["make_instance_set", "validate_instances", "save_instances", "load_instances"]

_REQUIRED = {"grid": torch.bool, "starts": torch.int64, "goals": torch.int64}
_OPTIONAL = {"goals_switch": torch.int64, "switch_step": torch.int64}


def make_instance_set(
    grid: torch.Tensor,
    starts: torch.Tensor,
    goals: torch.Tensor,
    goals_switch: torch.Tensor | None = None,
    switch_step: torch.Tensor | int | None = None,
    validate: bool = True,
) -> TensorDict:
    """Stack tensors into an instance set; single instances (no ``N`` dim) are accepted.

    Args:
        grid: ``[N, H, W]`` or ``[H, W]`` bool.
        starts: ``[N, M, 2]`` or ``[M, 2]`` int64.
        goals: same shape as ``starts``.
        goals_switch: optional goals after the formation switch.
        switch_step: the switch step (int or ``[N]``), default 30 when ``goals_switch`` is given.
        validate: run :func:`validate_instances`.
    """
    if grid.ndim == 2:
        grid, starts, goals = grid[None], starts[None], goals[None]
        if goals_switch is not None:
            goals_switch = goals_switch[None]
    N = grid.shape[0]
    data = {"grid": grid, "starts": starts, "goals": goals}
    if goals_switch is not None:
        data["goals_switch"] = goals_switch
        step = 30 if switch_step is None else switch_step
        data["switch_step"] = torch.as_tensor(step, dtype=torch.int64).expand(N).clone()
    elif switch_step is not None:
        raise ValueError("switch_step given without goals_switch")
    td = TensorDict(data, batch_size=[N])
    if validate:
        validate_instances(td)
    return td


def _check_cells(name: str, cells: torch.Tensor, grid: torch.Tensor) -> None:
    N, H, W = grid.shape
    r, c = cells[..., 0], cells[..., 1]
    off = (r < 0) | (r >= H) | (c < 0) | (c >= W)
    if off.any():
        n, i = off.nonzero()[0].tolist()
        raise ValueError(
            f"instance {n}: {name} of agent {i} at {tuple(cells[n, i].tolist())} is off the "
            f"{H}x{W} map"
        )
    blocked = grid[torch.arange(N)[:, None], r, c]
    if blocked.any():
        n, i = blocked.nonzero()[0].tolist()
        raise ValueError(
            f"instance {n}: {name} of agent {i} at {tuple(cells[n, i].tolist())} is on an obstacle"
        )
    flat = r * W + c
    srt = flat.sort(dim=1).values
    dup = srt[:, 1:] == srt[:, :-1]
    if dup.any():
        n, k = dup.nonzero()[0].tolist()
        cell = int(srt[n, k])
        agents = (flat[n] == cell).nonzero().flatten().tolist()
        raise ValueError(
            f"instance {n}: agents {agents} share the {name} cell {(cell // W, cell % W)}"
        )


def _check_reachable(name: str, grid: torch.Tensor, starts: torch.Tensor, goals: torch.Tensor):
    # imported here: maif.envs imports this module, and the BFS lives in maif.envs
    from maif.envs.bitbfs import reachable

    bad = ~reachable(grid, goals, starts)
    if bad.any():
        n, i = bad.nonzero()[0].tolist()
        raise ValueError(
            f"instance {n}: {name} {tuple(goals[n, i].tolist())} of agent {i} is unreachable "
            f"from {tuple(starts[n, i].tolist())}"
        )


def validate_instances(td: TensorDict) -> None:
    """Raise ``ValueError`` naming the first problem of an instance set.

    Checks keys, dtypes and shapes; starts and goals on the map, on free cells and distinct;
    every goal reachable from its start; for dynamic instances, every switched goal reachable
    from the first goal and ``switch_step >= 1``, or ``switch_step = 0`` with
    ``goals_switch = goals``: an instance without a switch in a set with dynamic ones (as
    :class:`maif.envs.InstanceMixture` writes them; ``MAiFEnv`` never switches it).
    """
    missing = [k for k in _REQUIRED if k not in td.keys()]
    if missing:
        raise ValueError(f"instance set is missing the keys {missing}")
    for key, dtype in {**_REQUIRED, **_OPTIONAL}.items():
        if key in td.keys() and td.get(key).dtype != dtype:
            raise ValueError(f"instance key {key!r} must be {dtype}, got {td.get(key).dtype}")
    if ("goals_switch" in td.keys()) != ("switch_step" in td.keys()):
        raise ValueError("goals_switch and switch_step must be given together")
    grid, starts, goals = td["grid"], td["starts"], td["goals"]
    if grid.ndim != 3:
        raise ValueError(f"grid must be [N, H, W], got {tuple(grid.shape)}")
    N = grid.shape[0]
    for key in ("starts", "goals", "goals_switch"):
        if key in td.keys():
            x = td[key]
            if x.ndim != 3 or x.shape[-1] != 2 or x.shape[:2] != starts.shape[:2]:
                raise ValueError(
                    f"{key} must be [N={N}, M, 2] like starts {tuple(starts.shape)}, "
                    f"got {tuple(x.shape)}"
                )
    if starts.shape[1] == 0:
        raise ValueError("instances need at least one agent")
    _check_cells("start", starts, grid)
    _check_cells("goal", goals, grid)
    _check_reachable("goal", grid, starts, goals)
    if "goals_switch" in td.keys():
        _check_cells("switched goal", td["goals_switch"], grid)
        _check_reachable("switched goal", grid, goals, td["goals_switch"])
        step = td["switch_step"]
        if step.shape != (N,) or (step < 0).any():
            raise ValueError(
                f"switch_step must be [N] with values >= 1 (or 0: no switch), got {step.tolist()}"
            )
        # switch_step 0 marks a static instance in a set with dynamic ones (an InstanceMixture)
        moved = (td["goals_switch"] != goals).flatten(1).any(1) & (step == 0)
        if moved.any():
            n = int(moved.nonzero()[0])
            raise ValueError(
                f"instance {n}: switch_step 0 means no switch, but its goals_switch "
                f"{td['goals_switch'][n].tolist()} differ from its goals {goals[n].tolist()}: "
                "give a switch_step >= 1, or goals_switch = goals"
            )


def save_instances(td: TensorDict, path: str | Path) -> Path:
    """Validate and write an instance set with ``memmap`` (the directory is created)."""
    validate_instances(td)
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    td.memmap(path, copy_existing=True)
    return path


def load_instances(path: str | Path, validate: bool = True) -> TensorDict:
    """Load an instance set written by :func:`save_instances` (or any ``td.memmap``).

    The files are opened read-only and never modified.

    Raises:
        ValueError: the directory is missing, not a TensorDict memmap, a file whose byte size
            differs from ``meta.json`` (truncated, or a shape larger than the data), or
            contents that fail :func:`validate_instances`.
    """
    path = Path(path)
    if not path.is_dir():
        raise ValueError(f"instance set directory {str(path)!r} does not exist")
    try:
        td = read_memmap(path)
    except ValueError as err:
        raise ValueError(f"instance set {str(path)!r} is unreadable: {err}") from None
    if validate:
        try:
            validate_instances(td)
        except ValueError as err:
            raise ValueError(f"instance set {str(path)!r}: {err}") from err
    return td
