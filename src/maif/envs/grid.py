"""String maps in POGEMA's style, for golden tests and small hand-made instances.

``.`` free, ``#`` obstacle, ``a``..``z`` agents (index = letter order), ``A``..``Z`` their goals.
An agent whose goal letter does not appear has its goal at its start.

Example:
    >>> from maif.envs.grid import parse_map
    >>> inst = parse_map('''
    ...     a.#
    ...     ..A
    ... ''')
    >>> inst["grid"].int().tolist(), inst["starts"].tolist(), inst["goals"].tolist()
    ([[0, 0, 1], [0, 0, 0]], [[0, 0]], [[1, 2]])
"""

from __future__ import annotations

import torch

__all__ = ["ACTION_LETTERS", "instances_from_maps", "parse_actions", "parse_map", "render_map"]

#: Letters of the five actions in scripted tests: up, down, left, right, wait.
ACTION_LETTERS = "UDLRW"


def parse_map(text: str) -> dict[str, torch.Tensor]:
    """Parse a string map into ``{"grid" [H, W] bool, "starts" [M, 2], "goals" [M, 2]}``.

    Leading/trailing blank lines and common indentation are ignored; whitespace inside a row
    is not allowed.

    Raises:
        ValueError: ragged rows, unknown characters, a repeated letter, a goal without an
            agent, or agent letters that skip one (``a`` and ``c`` without ``b``).
    """
    rows = [line.strip() for line in text.strip("\n").splitlines() if line.strip()]
    if not rows:
        raise ValueError("empty map")
    W = len(rows[0])
    grid = torch.zeros(len(rows), W, dtype=torch.bool)
    starts: dict[int, tuple[int, int]] = {}
    goals: dict[int, tuple[int, int]] = {}
    for r, row in enumerate(rows):
        if len(row) != W:
            raise ValueError(f"map row {r} has {len(row)} cells, row 0 has {W}")
        for c, ch in enumerate(row):
            if ch == "#":
                grid[r, c] = True
            elif ch == ".":
                pass
            elif "a" <= ch <= "z" or "A" <= ch <= "Z":
                table = starts if ch.islower() else goals
                k = ord(ch.lower()) - ord("a")
                if k in table:
                    raise ValueError(f"letter {ch!r} appears twice (row {r}, col {c})")
                table[k] = (r, c)
            else:
                raise ValueError(f"unknown map character {ch!r} at row {r}, col {c}")
    M = len(starts)
    if sorted(starts) != list(range(M)):
        raise ValueError(f"agent letters must be a, b, c, ... without gaps, got {sorted(starts)}")
    extra = sorted(set(goals) - set(starts))
    if extra:
        raise ValueError(f"goal {chr(ord('A') + extra[0])!r} has no agent")
    s = torch.tensor([starts[i] for i in range(M)], dtype=torch.int64).reshape(M, 2)
    g = torch.tensor([goals.get(i, starts[i]) for i in range(M)], dtype=torch.int64).reshape(M, 2)
    return {"grid": grid, "starts": s, "goals": g}


def render_map(
    grid: torch.Tensor, positions: torch.Tensor, goals: torch.Tensor | None = None
) -> str:
    """Inverse of :func:`parse_map` (agents drawn over their goals)."""
    chars = [["#" if bool(v) else "." for v in row] for row in grid.tolist()]
    if goals is not None:
        for i, (r, c) in enumerate(goals.tolist()):
            chars[r][c] = chr(ord("A") + i)
    for i, (r, c) in enumerate(positions.tolist()):
        chars[r][c] = chr(ord("a") + i)
    return "\n".join("".join(row) for row in chars)


def instances_from_maps(*texts: str, **kwargs):
    """An instance set ``[N]`` with one instance per string map (all of the same size).

    Keyword arguments (``goals_switch``, ``switch_step``, ``validate``) go to
    :func:`maif.data.make_instance_set`.

    Example:
        >>> instances_from_maps("a.A", "A.a")["starts"].tolist()
        [[[0, 0]], [[0, 2]]]
    """
    from maif.data.instances import make_instance_set

    maps = [parse_map(t) for t in texts]
    shapes = {(tuple(m["grid"].shape), m["starts"].shape[0]) for m in maps}
    if len(shapes) != 1:
        raise ValueError(f"all maps must share the map size and agent count, got {shapes}")
    return make_instance_set(
        torch.stack([m["grid"] for m in maps]),
        torch.stack([m["starts"] for m in maps]),
        torch.stack([m["goals"] for m in maps]),
        **kwargs,
    )


def parse_actions(*moves: str) -> torch.Tensor:
    """One-hot actions ``[B, M, 5]`` bool from one string per env over ``U D L R W``.

    Example:
        >>> parse_actions("RW").int().tolist()
        [[[0, 0, 0, 1, 0], [0, 0, 0, 0, 1]]]
    """
    bad = [ch for m in moves for ch in m if ch not in ACTION_LETTERS]
    if bad:
        raise ValueError(f"unknown action letter {bad[0]!r}; use one of {ACTION_LETTERS}")
    idx = torch.tensor([[ACTION_LETTERS.index(ch) for ch in m] for m in moves])
    return torch.nn.functional.one_hot(idx, 5).bool()
