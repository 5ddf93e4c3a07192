"""Rendering of MAiF states and episodes: RGB frames, GIFs and ``maif render``.

* :func:`render_frame` draws one state: obstacles dark grey, agent ``i`` a filled disc in
  colour ``i``, its current goal an outlined square in the same colour, and a caption strip
  below the map with the step and the formation deviation ``F``.
* :func:`render_env` draws env ``index`` of a :class:`~maif.envs.MAiFEnv` (or a
  ``TransformedEnv`` over one).
* :func:`rollout_frames` rolls out any policy (a callable ``td -> td`` that writes
  ``("agents", "action")``, e.g. a TorchRL actor) and returns the frames of env 0;
  :func:`replay_frames` draws the joint paths of a solution set (DESIGN §2), which covers the
  planners and the learned policy once its solutions are written.
* :func:`render_main` is ``maif render instances=DIR index=0 solver=random out=episode.gif
  [solutions=DIR] [max_steps=256] [seed=0] [fps=8] [cell=16]``.

Example:
    >>> import torch
    >>> from maif.envs.grid import parse_map
    >>> from maif.envs.render import render_frame
    >>> inst = parse_map('''
    ...     a.#
    ...     ..A
    ... ''')
    >>> frame = render_frame(inst["grid"], inst["starts"], inst["goals"], 2.0, cell=16)
    >>> frame.shape, frame.dtype.name
    ((46, 48, 3), 'uint8')
"""

from __future__ import annotations

import colorsys
import logging
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from PIL import Image, ImageDraw, ImageFont
from tensordict import TensorDictBase

from maif.metrics import formation_deviation, goals_at

__all__ = [
    "HELP",
    "CAPTION_HEIGHT",
    "POLICIES",
    "agent_colors",
    "random_policy",
    "render_env",
    "render_frame",
    "render_main",
    "replay_frames",
    "rollout_frames",
    "write_gif",
]

logger = logging.getLogger(__name__)

#: Height in pixels of the caption strip under the map.
CAPTION_HEIGHT = 14
_FREE = (255, 255, 255)
_OBSTACLE = (64, 64, 64)
_GRID_LINE = (225, 225, 225)
_TEXT = (0, 0, 0)
_CAPTION_BG = (240, 240, 240)


def agent_colors(num_agents: int) -> np.ndarray:
    """Distinct RGB colours ``uint8 [M, 3]``, one per agent index (golden-ratio hues).

    Example:
        >>> agent_colors(3).shape
        (3, 3)
    """
    out = np.empty((num_agents, 3), dtype=np.uint8)
    for i in range(num_agents):
        h = (i * 0.618033988749895) % 1.0
        s, v = (0.85, 0.85) if i % 2 == 0 else (0.6, 0.7)
        out[i] = [round(255 * x) for x in colorsys.hsv_to_rgb(h, s, v)]
    return out


def _as_numpy(x, dtype) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=dtype)


def render_frame(
    grid: torch.Tensor | np.ndarray,
    positions: torch.Tensor | np.ndarray,
    goals: torch.Tensor | np.ndarray,
    formation_deviation: float | None = None,
    cell: int = 16,
    *,
    step: int | None = None,
) -> np.ndarray:
    """Draw one MAiF state as an RGB image.

    Args:
        grid: ``[H, W]`` bool, ``True`` = obstacle.
        positions: ``[M, 2]`` agent cells ``(row, col)``.
        goals: ``[M, 2]`` the agents' current goals.
        formation_deviation: ``F`` written in the caption (omitted when ``None``).
        cell: side of one grid cell in pixels (``>= 4``).
        step: time step written in the caption (omitted when ``None``).

    Returns:
        ``uint8 [H * cell + CAPTION_HEIGHT, W * cell, 3]``.

    Example:
        >>> import numpy as np
        >>> img = render_frame(np.zeros((2, 3), bool), [[0, 0]], [[1, 2]], cell=8)
        >>> img.shape, img[4, 4].tolist()  # agent 0 at the centre of cell (0, 0)
        ((30, 24, 3), [217, 33, 33])
    """
    grid = _as_numpy(grid, bool)
    positions = _as_numpy(positions, np.int64).reshape(-1, 2)
    goals = _as_numpy(goals, np.int64).reshape(-1, 2)
    if grid.ndim != 2:
        raise ValueError(f"grid must be [H, W], got shape {grid.shape}")
    if positions.shape != goals.shape:
        raise ValueError(f"positions {positions.shape} and goals {goals.shape} differ in shape")
    if cell < 4:
        raise ValueError(f"cell must be >= 4 pixels, got {cell}")
    H, W = grid.shape
    base = np.where(grid[..., None], np.array(_OBSTACLE, np.uint8), np.array(_FREE, np.uint8))
    base = base.astype(np.uint8).repeat(cell, 0).repeat(cell, 1)
    line = np.zeros(base.shape[:2], dtype=bool)
    line[::cell, :] = True
    line[:, ::cell] = True
    base[line & ~grid.repeat(cell, 0).repeat(cell, 1)] = _GRID_LINE
    img = Image.new("RGB", (W * cell, H * cell + CAPTION_HEIGHT), _CAPTION_BG)
    img.paste(Image.fromarray(base), (0, 0))
    draw = ImageDraw.Draw(img)
    colors = [tuple(int(v) for v in c) for c in agent_colors(len(positions))]
    width = max(1, cell // 8)
    for i, (r, c) in enumerate(goals.tolist()):  # drawing loops over agents (not a hot path)
        draw.rectangle(
            [c * cell + 1, r * cell + 1, (c + 1) * cell - 2, (r + 1) * cell - 2],
            outline=colors[i],
            width=width,
        )
    m = max(1, cell // 5) if cell >= 8 else 0
    for i, (r, c) in enumerate(positions.tolist()):
        draw.ellipse(
            [c * cell + m, r * cell + m, (c + 1) * cell - 1 - m, (r + 1) * cell - 1 - m],
            fill=colors[i],
        )
    parts = []
    if step is not None:
        parts.append(f"t={step}")
    if formation_deviation is not None:
        parts.append(f"F={float(formation_deviation):g}")
    if parts:
        draw.text((2, H * cell + 1), " ".join(parts), fill=_TEXT, font=ImageFont.load_default())
    return np.asarray(img, dtype=np.uint8)


def _base_env(env):
    base = getattr(env, "base_env", env)
    for attr in ("grid", "position", "goal", "step_count"):
        if not hasattr(base, attr):
            raise ValueError(
                f"render_env needs a MAiFEnv (or a TransformedEnv of one), got {env!r}"
            )
    return base


def render_env(env, index: int = 0, cell: int = 16) -> np.ndarray:
    """Draw the current state of env ``index`` of a ``MAiFEnv`` (or a ``TransformedEnv``).

    Example:
        >>> from maif.envs import InstanceGenerator, MAiFEnv
        >>> env = MAiFEnv(generator=InstanceGenerator(8, 3, 2, seed=0), batch_size=[2])
        >>> _ = env.reset()
        >>> render_env(env, index=1, cell=4).shape
        (46, 32, 3)
    """
    base = _base_env(env)
    B = base.grid.shape[0]
    if not 0 <= index < B:
        raise ValueError(f"env index {index} out of range for a batch of {B}")
    pos, goal = base.position[index], base.goal[index]
    F = float(formation_deviation(pos, goal))
    return render_frame(base.grid[index], pos, goal, F, cell=cell, step=int(base.step_count[index]))


def random_policy(env, seed: int = 0) -> Callable[[TensorDictBase], TensorDictBase]:
    """A seeded uniform-random policy ``td -> td`` for a ``MAiFEnv`` (one-hot actions).

    Example:
        >>> from maif.envs import InstanceGenerator, MAiFEnv
        >>> env = MAiFEnv(generator=InstanceGenerator(8, 3, 2, seed=0), batch_size=[1])
        >>> td = random_policy(env, seed=0)(env.reset())
        >>> td["agents", "action"].sum(-1).tolist()
        [[1, 1]]
    """
    base = _base_env(env)
    gen = torch.Generator().manual_seed(int(seed))
    B, M = base.batch_size[0], base.num_agents
    dtype = base.action_spec["agents", "action"].dtype

    def policy(td: TensorDictBase) -> TensorDictBase:
        a = torch.randint(0, 5, (B, M), generator=gen)
        td.set(("agents", "action"), torch.nn.functional.one_hot(a, 5).to(dtype).to(td.device))
        return td

    return policy


#: ``solver=NAME`` of ``maif render`` -> factory ``(env, seed) -> policy``. Add learned or
#: scripted policies here; planners go through ``solutions=DIR``.
POLICIES: dict[str, Callable] = {"random": random_policy}


def rollout_frames(
    env,
    policy: Callable[[TensorDictBase], TensorDictBase],
    max_steps: int = 256,
    index: int = 0,
    cell: int = 16,
) -> list[np.ndarray]:
    """Roll out ``policy`` from a fresh reset and draw env ``index`` at every step.

    Stops when env ``index`` is done or after ``max_steps`` steps.

    Args:
        env: a ``MAiFEnv`` or a ``TransformedEnv`` over one (e.g. with a preference).
        policy: any callable ``td -> td`` writing ``("agents", "action")`` (a TorchRL actor).
        max_steps: step limit of the rollout.
        index: which env of the batch to draw.
        cell: pixels per cell.

    Returns:
        The frames, ``t = 0..T``.

    Example:
        >>> from maif.envs import InstanceGenerator, MAiFEnv
        >>> env = MAiFEnv(generator=InstanceGenerator(8, 3, 2, seed=0), batch_size=[1])
        >>> len(rollout_frames(env, random_policy(env), max_steps=5, cell=4))
        6
    """
    from torchrl.envs.utils import step_mdp

    td = env.reset()
    frames = [render_env(env, index, cell)]
    finished = torch.zeros(td.shape[0], 1, dtype=torch.bool, device=td.device)
    for _ in range(max_steps):
        if bool(finished.any()):  # other envs of the batch that ended sit out
            td.set("_step", ~finished)
        td = env.step(policy(td))
        frames.append(render_env(env, index, cell))
        finished = finished | td["next", "done"].reshape(-1, 1)
        if bool(finished[index]):
            break
        td = step_mdp(td)
    return frames


def replay_frames(
    instance: TensorDictBase,
    paths: torch.Tensor,
    cell: int = 16,
    makespan: int | None = None,
) -> list[np.ndarray]:
    """Draw the joint paths ``[M, T+1, 2]`` of one solved instance (DESIGN §2), ``t = 0..T_end``.

    Solution sets pad every path to the set's longest one by repeating its last cell, so the
    replay stops at the instance's own end: ``makespan`` when given (a solved instance's
    ``makespan`` column), else the last step at which any agent moves. The goals switch at
    ``switch_step`` for dynamic instances (a switch after the last move is still shown).

    Example:
        >>> import torch
        >>> from maif.data import make_instance_set
        >>> from maif.envs.grid import parse_map
        >>> inst = make_instance_set(**parse_map("a.A"))[0]
        >>> paths = torch.tensor([[[0, 0], [0, 1], [0, 2], [0, 2], [0, 2]]])  # padded to T = 4
        >>> len(replay_frames(inst, paths, cell=4))  # makespan 2: t = 0, 1, 2
        3
    """
    grid = instance["grid"]
    M = instance["starts"].shape[0]
    if paths.ndim != 3 or paths.shape[0] != M or paths.shape[-1] != 2:
        raise ValueError(
            f"paths must be [M={M}, T+1, 2] for this instance, got {list(paths.shape)}"
        )
    T = paths.shape[1] - 1
    sw = instance.get("goals_switch", None)
    step = instance.get("switch_step", None)
    if makespan is None:
        moved = (paths[:, 1:] != paths[:, :-1]).any(-1).any(0).nonzero()
        end = int(moved[-1]) + 1 if moved.numel() else 0
        if sw is not None and step is not None:
            end = max(end, min(int(step), T))
    else:
        end = int(makespan)
        if not 0 <= end <= T:
            raise ValueError(f"makespan {end} outside the paths' 0..{T} steps")
    t = torch.arange(end + 1)
    goals = goals_at(t, instance["goals"], sw, step)  # [T_end+1, M, 2]
    pos = paths[:, : end + 1].transpose(0, 1)
    F = formation_deviation(pos, goals)
    return [
        render_frame(grid, pos[k], goals[k], float(F[k]), cell=cell, step=k) for k in range(len(t))
    ]


def write_gif(
    frames: list[np.ndarray], out: str | Path, fps: float = 8, hold_s: float = 1.0
) -> Path:
    """Write frames as a looping GIF at ``fps`` frames per second; returns the path.

    The last frame is held for ``hold_s`` seconds (at least one frame time) so a viewer sees
    the final state before the loop restarts. imageio >= 2.28 reads ``duration`` in
    milliseconds per frame (GIF stores it in hundredths of a second); Pillow merges identical
    consecutive frames into one longer frame.

    Example:
        >>> import tempfile, numpy as np
        >>> from PIL import Image
        >>> frames = [np.full((4, 4, 3), 80 * k, np.uint8) for k in range(3)]
        >>> with tempfile.TemporaryDirectory() as d:
        ...     path = write_gif(frames, d + "/a.gif", fps=5)
        ...     with Image.open(path) as im:
        ...         im.n_frames, im.info["duration"]
        (3, 200)
    """
    import imageio.v2 as imageio

    if not frames:
        raise ValueError("no frames to write")
    if not fps > 0:
        raise ValueError(f"fps must be > 0, got {fps}")
    if not hold_s >= 0:
        raise ValueError(f"hold_s must be >= 0, got {hold_s}")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    frame_ms = 1000.0 / float(fps)
    durations = [frame_ms] * (len(frames) - 1) + [max(frame_ms, 1000.0 * hold_s)]
    # Pillow takes a per-frame list only for several frames
    imageio.mimsave(out, frames, duration=durations if len(frames) > 1 else durations[0], loop=0)
    return out


def _render_help():
    from maif.cli import REQUIRED, CommandHelp

    meaning = {
        "instances": "instance set directory",
        "index": "which instance",
        "solver": f"policy to roll out: {', '.join(sorted(POLICIES))}",
        "solutions": "replay this solution set's paths instead (any solver, maif evaluate)",
        "out": "the GIF to write",
        "max_steps": "rollout step limit",
        "seed": "seed of the random policy",
        "fps": "frames per second (the last frame is held 1 s)",
        "cell": "pixels per grid cell",
    }
    return CommandHelp(
        usage="render instances=DIR [index=0] [solver=random | solutions=DIR] [out=episode.gif]",
        purpose="Write a GIF of one episode of instance `index`: a rollout of a policy, or the "
        "replay of a solution set's paths up to the instance's makespan.",
        keys=[
            (k, REQUIRED if k == "instances" else v, meaning[k]) for k, v in _RENDER_KEYS.items()
        ],
        examples=["maif render instances=sets/32x32_m10 index=0 solver=random out=episode.gif"],
    )


#: what ``maif render --help`` prints.
HELP = _render_help

_RENDER_KEYS = {
    "instances": None,
    "index": "0",
    "solver": "random",
    "solutions": None,
    "out": "episode.gif",
    "max_steps": "256",
    "seed": "0",
    "fps": "8",
    "cell": "16",
}


def _parse_overrides(argv: list[str]) -> dict[str, str]:
    args = dict(_RENDER_KEYS)
    for item in argv:
        key, sep, value = item.partition("=")
        key = key.lstrip("+")
        if not sep or not key:
            raise ValueError(f"expected key=value, got {item!r}")
        if key not in _RENDER_KEYS:
            raise ValueError(f"unknown argument {key!r}; known: {sorted(_RENDER_KEYS)}")
        args[key] = value
    return args


def _int_arg(args: dict[str, str], key: str, minimum: int) -> int:
    try:
        v = int(args[key])
    except (TypeError, ValueError):
        raise ValueError(f"{key} must be an integer, got {args[key]!r}") from None
    if v < minimum:
        raise ValueError(f"{key} must be >= {minimum}, got {v}")
    return v


def render_main(argv: list[str]) -> int:
    """``maif render instances=DIR index=0 solver=random out=episode.gif [solutions=DIR] ...``.

    Rolls out one episode of instance ``index`` with the policy named by ``solver`` (see
    :data:`POLICIES`; ``random`` is seeded by ``seed``), or, with ``solutions=DIR``, replays
    the paths of a solution set, and writes a GIF at ``fps`` frames per second.

    Raises:
        ValueError: missing instance or solution directory, ``index`` out of range, an unknown
            solver or argument.

    Example:
        >>> import tempfile, os
        >>> from maif.data import save_instances
        >>> from maif.envs import InstanceGenerator
        >>> tmp = tempfile.TemporaryDirectory()  # removed with the test
        >>> d = tmp.name
        >>> _ = save_instances(InstanceGenerator(8, 3, 2, seed=0).sample(2), d + "/inst")
        >>> render_main([f"instances={d}/inst", "index=1", f"out={d}/ep.gif", "max_steps=4"])
        0
        >>> os.path.getsize(f"{d}/ep.gif") > 0
        True
    """
    from maif.cli import is_help, print_help
    from maif.data.instances import load_instances
    from maif.envs.maif_env import MAiFEnv

    if is_help(argv):
        return print_help("render")
    args = _parse_overrides(list(argv))
    if args["instances"] is None:
        raise ValueError("maif render needs instances=DIR")
    instances = load_instances(args["instances"])
    N = instances.shape[0]
    index = _int_arg(args, "index", 0)
    if index >= N:
        raise ValueError(f"index {index} out of range: {args['instances']!r} holds {N} instances")
    max_steps = _int_arg(args, "max_steps", 1)
    seed = _int_arg(args, "seed", 0)
    cell = _int_arg(args, "cell", 4)
    try:
        fps = float(args["fps"])
    except ValueError:
        raise ValueError(f"fps must be a number, got {args['fps']!r}") from None
    if fps <= 0:
        raise ValueError(f"fps must be > 0, got {fps}")
    if args["solutions"] is not None:
        sol_dir = Path(args["solutions"])
        if not sol_dir.is_dir():
            raise ValueError(f"solution set directory {str(sol_dir)!r} does not exist")
        from maif.data.memmap import read_memmap  # size-checked and read-only (issue 10)

        solutions = read_memmap(sol_dir)
        if solutions.get("paths", None) is None:
            raise ValueError(f"solution set {str(sol_dir)!r} has no 'paths' entry")
        if index >= solutions.shape[0]:
            raise ValueError(
                f"index {index} out of range: {str(sol_dir)!r} holds {solutions.shape[0]} solutions"
            )
        makespan = None
        if solutions.get("success", None) is not None and bool(solutions["success"][index]):
            makespan = int(solutions["makespan"][index])
        frames = replay_frames(
            instances[index], solutions["paths"][index].clone(), cell=cell, makespan=makespan
        )
        what = f"solutions {str(sol_dir)!r}"
    else:
        name = args["solver"]
        if name not in POLICIES:
            raise ValueError(
                f"unknown solver {name!r} for maif render; known: {sorted(POLICIES)} "
                "(planners and trained policies: pass solutions=DIR of their solution set)"
            )
        env = MAiFEnv(instances[index : index + 1], batch_size=[1], max_steps=max_steps)
        frames = rollout_frames(env, POLICIES[name](env, seed), max_steps=max_steps, cell=cell)
        what = f"solver {name!r}"
    out = write_gif(frames, args["out"], fps=fps)
    logger.info("wrote %d frames of instance %d (%s) to %s", len(frames), index, what, out)
    return 0
