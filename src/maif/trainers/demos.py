"""Demonstrations in the trainer (DQfD / RLPD style): a never-evicted demo buffer and batch mixing.

:class:`DemoReplay` loads one or several demonstration sets (DESIGN §2, written by
``maif demonstrate``) into their own replay buffer, sized to hold every row, so demonstrations
are never evicted (DQfD). Each update draws ``round_stochastic(ratio * batch_size)`` rows from
it and the rest from the collected buffer (RLPD's symmetric sampling at ``ratio = 0.5``); the
ratio follows a :mod:`maif.objectives.schedules` schedule from ``demo.ratio`` to
``demo.ratio_end`` over ``demo.decay_updates`` online updates. Stochastic rounding keeps the
expected share exact at any batch size.

Agent counts. Rows of different team sizes ``M`` do not stack. The rows are grouped by ``M`` at
load; at each curriculum level only the rows with the level's ``M`` are sampled, and the count
kept and skipped is logged. A level with no demonstration of its ``M`` trains without demos
(logged as a warning); pre-training needs demonstrations for the first level's ``M`` (an
error otherwise).

n-step returns. Demonstration rows stay one-step transitions: with ``loss.n_step > 1`` they get
``steps_to_next_obs = 1`` (``steps_key``) when their set lacks it. A one-step TD target is
right for any row, whichever policy made it; an n-step sum along a plan would value the
planner's actions for ``n - 1`` steps, under the ``P`` preferences the envelope loss trains
each row on while the plan was chosen for one (and the rows of a set need not be stored in
episode order).

Checkpoints. The demo buffer is not saved: a resumed run reloads it from ``demo.dataset``.
:meth:`DemoReplay.state_dict` stores a fingerprint of every dataset directory (a SHA-256 over
its ``demos.json``, every shard's ``meta.json`` files and every file's relative path and size),
and :meth:`DemoReplay.check_state` raises a ``ValueError`` naming the directory if one is
missing or changed.

Example:
    >>> import tempfile, torch
    >>> from tensordict import TensorDict
    >>> from maif.data.trajectories import TransitionWriter
    >>> with tempfile.TemporaryDirectory() as d:
    ...     rows = TensorDict({"x": torch.zeros(6, 3), "demo": torch.ones(6, 1, dtype=bool)}, [6])
    ...     rows["agents"] = TensorDict({"a": torch.zeros(6, 2, 1)}, [6, 2])
    ...     _ = TransitionWriter(d).write(rows)
    ...     demos = DemoReplay(d, keys=["x", ("agents", "a")])
    ...     demos.use_agents(2), demos.sample(4).batch_size
    (6, torch.Size([4]))
"""

from __future__ import annotations

import hashlib
import logging
import warnings
from collections.abc import Sequence
from pathlib import Path

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from maif.objectives.demonstration import DemonstrationMarginLoss
from maif.objectives.schedules import make_schedule
from maif.solvers.escape import make_escape

__all__ = [
    "DemoReplay",
    "dataset_fingerprint",
    "demo_count",
    "demo_directories",
    "make_demo_loss",
    "mix_batches",
    "ratio_schedule",
]

log = logging.getLogger(__name__)

DEMO_KEY = "demo"


def demo_directories(dataset) -> list[Path]:
    """``demo.dataset`` (one directory, a list of them, or ``None``) as a list of paths."""
    if dataset is None:
        return []
    if isinstance(dataset, (str, Path)):
        dataset = [dataset]
    dirs = [Path(str(d)) for d in dataset]
    if len(set(dirs)) != len(dirs):
        raise ValueError(f"demo.dataset lists a directory twice: {[str(d) for d in dirs]}")
    return dirs


def _shard_dirs(path: Path) -> list[Path]:
    return sorted(p for p in path.glob("shard_*") if p.is_dir() and not p.name.endswith(".tmp"))


def dataset_fingerprint(path: str | Path) -> str:
    """SHA-256 of a dataset directory's metadata (``demos.json``, shard ``meta.json`` files)
    and of every file's relative path and size: cheap on large sets, and any rewrite of the
    set (other rows, other shards, other keys or shapes) changes it.

    Raises:
        ValueError: the directory is missing or holds no shard.
    """
    path = Path(path)
    if not path.is_dir():
        raise ValueError(f"demonstration set {str(path)!r} does not exist")
    shards = _shard_dirs(path)
    if not shards:
        raise ValueError(f"demonstration set {str(path)!r} holds no shard_* directories")
    h = hashlib.sha256()
    files = [path / "demos.json"] if (path / "demos.json").is_file() else []
    for shard in shards:
        files += sorted(p for p in shard.rglob("*") if p.is_file())
    for f in files:
        rel = f.relative_to(path).as_posix()
        h.update(f"{rel}\0{f.stat().st_size}\0".encode())
        if f.name.endswith(".json"):
            h.update(f.read_bytes())
    return h.hexdigest()


def ratio_schedule(demo_cfg):
    """The demo-ratio schedule (``step`` = online updates since pre-training)."""
    end = demo_cfg.ratio if demo_cfg.ratio_end is None else demo_cfg.ratio_end
    for name, value in (("demo.ratio", demo_cfg.ratio), ("demo.ratio_end", end)):
        if not 0.0 <= value <= 1.0:
            raise ValueError(f"{name} must lie in [0, 1], got {value}")
    kind = "constant" if end == demo_cfg.ratio else demo_cfg.decay_kind
    return make_schedule(kind, demo_cfg.ratio, end, demo_cfg.decay_updates)


def demo_count(ratio: float, batch_size: int, generator: torch.Generator | None = None) -> int:
    """Rows of a batch drawn from the demos: ``ratio * batch_size`` stochastically rounded.

    Example:
        >>> demo_count(0.25, 16), demo_count(0.0, 16), demo_count(1.0, 16)
        (4, 0, 16)
    """
    x = ratio * batch_size
    n = int(x)
    if x > n and float(torch.rand((), generator=generator)) < x - n:
        n += 1
    return n


def mix_batches(collected: TensorDictBase | None, demos: TensorDictBase | None, keys) -> TensorDict:
    """One batch: the collected rows (``"demo"`` False) then the demo rows, on ``keys``.

    ``index`` and ``priority_weight`` of a prioritized collected sample are kept (demo rows get
    weight 1).
    """
    parts = []
    extra = [k for k in ("index", "priority_weight") if collected is not None and k in collected]
    if collected is not None and collected.numel():
        c = collected.select(*keys, *extra)
        c.set(DEMO_KEY, torch.zeros(c.shape[0], 1, dtype=torch.bool))
        parts.append(c)
    if demos is not None and demos.numel():
        d = demos.select(*keys)
        d.set(DEMO_KEY, torch.ones(d.shape[0], 1, dtype=torch.bool))
        if "priority_weight" in extra:
            weight = collected["priority_weight"]
            d.set("priority_weight", torch.ones(d.shape[0], dtype=weight.dtype))
        if "index" in extra:
            d.set("index", torch.full((d.shape[0],), -1, dtype=collected["index"].dtype))
        parts.append(d)
    if not parts:
        raise ValueError("an update needs at least one row (collected or demonstration)")
    return torch.cat(parts) if len(parts) > 1 else parts[0]


def make_demo_loss(value_network, demo_cfg, team_reduction=None) -> DemonstrationMarginLoss:
    """The margin loss of ``demo`` on the envelope loss's network (and team reduction)."""
    if not demo_cfg.stall_weight >= 0:
        raise ValueError(f"demo.stall_weight must be >= 0, got {demo_cfg.stall_weight}")
    return DemonstrationMarginLoss(
        value_network,
        margin=demo_cfg.margin,
        weight=demo_cfg.margin_weight,
        team_reduction=team_reduction,
        stall=make_escape(demo_cfg.stall_patience, name="demo.stall_patience"),
        stall_weight=demo_cfg.stall_weight,
        goal_margin=demo_cfg.goal_margin,
    )


class DemoReplay:
    """The demonstration rows of one or several demonstration sets, grouped by agent count.

    Args:
        dataset: a demonstration-set directory or a list of them.

    Keyword Args:
        keys: the transition keys to keep (the trainer's: its loss's in-keys); every demo row
            must hold them, except ``steps_key``.
        seed: seeds the demo sampler (the collected buffer has its own).
        steps_key: the n-step rows' step count (``"steps_to_next_obs"``, one of ``keys``): a
            set without it is one-step and gets ``1`` there. ``None``: one-step training.
    """

    def __init__(
        self,
        dataset,
        *,
        keys: Sequence[NestedKey],
        seed: int | None = None,
        steps_key: NestedKey | None = None,
    ) -> None:
        self.directories = demo_directories(dataset)
        if not self.directories:
            raise ValueError("DemoReplay needs at least one demonstration-set directory")
        self.keys = list(keys)
        if steps_key is not None and steps_key not in self.keys:
            raise ValueError(f"steps_key {steps_key!r} must be one of keys {self.keys}")
        self.steps_key = steps_key
        self.fingerprints = {str(d): dataset_fingerprint(d) for d in self.directories}
        self._by_agents: dict[int, list[TensorDict]] = {}
        for directory in self.directories:
            for shard in _shard_dirs(directory):
                self._add_shard(directory, shard)
        self.generator = torch.Generator()
        if seed is not None:
            self.generator.manual_seed(seed)
        self.num_agents: int | None = None
        self.buffer: TensorDictReplayBuffer | None = None
        self._buffers: dict[int, TensorDictReplayBuffer | None] = {}  # built by use_agents
        #: the ratio schedule and pre-training budget (set by :meth:`from_config`)
        self.schedule = make_schedule("constant", 0.0, 0.0, 0)
        self.pretrain_updates = 0
        #: pre-training updates done (saved in checkpoints)
        self.pretrained = 0

    @classmethod
    def from_config(
        cls,
        demo_cfg,
        keys: Sequence[NestedKey],
        seed: int | None = None,
        steps_key: NestedKey | None = None,
    ):
        """A :class:`DemoReplay` of ``demo.dataset`` with its ratio schedule and pre-training."""
        if demo_cfg.pretrain_updates < 0 or demo_cfg.decay_updates < 0:
            raise ValueError("demo.pretrain_updates and demo.decay_updates must be >= 0")
        schedule = ratio_schedule(demo_cfg)
        out = cls(demo_cfg.dataset, keys=keys, seed=seed, steps_key=steps_key)
        out.schedule = schedule
        out.pretrain_updates = int(demo_cfg.pretrain_updates)
        return out

    def ratio(self, online_updates: int) -> float:
        """The demo share of a batch after ``online_updates`` updates past pre-training."""
        return float(self.schedule(online_updates))

    def batch(self, replay_buffer, batch_size: int, online_updates: int) -> TensorDict:
        """A mixed batch: ``demo_count(ratio)`` demo rows, the rest from ``replay_buffer``."""
        n = demo_count(self.ratio(online_updates), batch_size, self.generator) if len(self) else 0
        collected = None
        if n < batch_size:
            with warnings.catch_warnings():  # the collected share differs from the buffer's
                # batch_size by design; torchrl warns of "conflicting batch_sizes" otherwise
                warnings.filterwarnings("ignore", "Got conflicting batch_sizes", UserWarning)
                collected = replay_buffer.sample(batch_size - n)
        return mix_batches(collected, self.sample(n) if n else None, self.keys)

    def pretrain_batch(self, batch_size: int) -> TensorDict:
        """A batch of demonstrations only (pre-training)."""
        return mix_batches(None, self.sample(batch_size), self.keys)

    def _add_shard(self, directory: Path, shard: Path) -> None:
        try:
            rows = TensorDict.load_memmap(shard)
        except Exception as err:  # noqa: BLE001
            raise ValueError(f"demonstration shard {str(shard)!r} is unreadable: {err}") from err
        one_step = self.steps_key is not None and rows.get(self.steps_key, None) is None
        for key in [*self.keys, DEMO_KEY]:
            if rows.get(key, None) is None and not (one_step and key == self.steps_key):
                raise ValueError(
                    f"demonstration set {str(directory)!r} (shard {shard.name}) has no {key!r}: "
                    "write it with `maif demonstrate` for this training config"
                )
        if not bool(rows[DEMO_KEY].all()):
            raise ValueError(
                f"demonstration set {str(directory)!r} (shard {shard.name}) has rows with "
                "demo=False: only demonstration rows belong in demo.dataset"
            )
        M = int(rows["agents"].batch_size[-1])
        kept = rows.select(*self.keys, strict=False).to_tensordict()
        if one_step:
            kept.set(self.steps_key, torch.ones(kept.shape, dtype=torch.int64))
        self._by_agents.setdefault(M, []).append(kept)

    @property
    def counts(self) -> dict[int, int]:
        """Demo rows per agent count."""
        return {M: sum(p.shape[0] for p in parts) for M, parts in self._by_agents.items()}

    def use_agents(self, num_agents: int) -> int:
        """Sample only the rows with ``num_agents`` agents from now on; returns their count.

        Each agent count's buffer is built once (a level with several team sizes switches
        between them every batch)."""
        if num_agents == self.num_agents:
            return len(self)
        self.num_agents = num_agents
        if num_agents in self._buffers:
            self.buffer = self._buffers[num_agents]
            return len(self)
        parts = self._by_agents.get(num_agents, [])
        n = sum(p.shape[0] for p in parts)
        skipped = sum(self.counts.values()) - n
        if n == 0:
            log.warning(
                "no demonstration rows with %d agents (the set holds %s rows per agent count): "
                "this level trains without demonstrations",
                num_agents,
                self.counts,
            )
            self.buffer = self._buffers[num_agents] = None
            return 0
        log.info(
            "demonstrations: %d rows with %d agents (%d rows of other agent counts skipped)",
            n,
            num_agents,
            skipped,
        )
        self.buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(n), batch_size=1)
        self.buffer.extend(torch.cat(parts) if len(parts) > 1 else parts[0])
        self._buffers[num_agents] = self.buffer
        return n

    def __len__(self) -> int:
        return 0 if self.buffer is None else len(self.buffer)

    def sample(self, n: int) -> TensorDict:
        """``n`` rows drawn uniformly with replacement (the demo buffer is never evicted)."""
        if self.buffer is None:
            raise ValueError(
                f"no demonstration rows with {self.num_agents} agents to sample "
                f"(rows per agent count: {self.counts})"
            )
        idx = torch.randint(len(self.buffer), (n,), generator=self.generator)
        return self.buffer[idx]

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict:
        """Fingerprints of the sets and the sampler's RNG (the rows are not saved)."""
        return {
            "fingerprints": dict(self.fingerprints),
            "rng": self.generator.get_state(),
            "pretrained": self.pretrained,
        }

    def check_state(self, state: dict) -> None:
        """Raise ``ValueError`` unless the sets are those the checkpoint was trained on."""
        saved = state["fingerprints"]
        for directory, fp in saved.items():
            if directory not in self.fingerprints:
                raise ValueError(
                    f"the checkpoint was trained with demonstration set {directory!r}, which "
                    f"demo.dataset no longer lists ({list(self.fingerprints)})"
                )
            if self.fingerprints[directory] != fp:
                raise ValueError(
                    f"demonstration set {directory!r} changed since the checkpoint was written "
                    "(its files or metadata differ): restore it or start a new run"
                )
        extra = sorted(set(self.fingerprints) - set(saved))
        if extra:
            raise ValueError(
                f"demo.dataset lists {extra}, which the checkpoint was not trained with"
            )
        self.generator.set_state(state["rng"])
        self.pretrained = int(state.get("pretrained", 0))
