"""Curriculum: grow the map or the team once the recent success rate is high (paper §V-B).

Example:
    >>> import torch
    >>> from maif.trainers.curriculum import Curriculum
    >>> cur = Curriculum([(30, 5), (32, 10)], threshold=0.9, window=4)
    >>> done = torch.ones(4, 1, dtype=torch.bool)
    >>> cur.record(terminated=done, done=done)
    True
    >>> cur.level, cur.current
    (1, (32, 10))
"""

from __future__ import annotations

import dataclasses
import logging
from collections import deque
from collections.abc import Sequence

import torch

from maif.trainers.config import LevelConfig

__all__ = ["Curriculum"]

logger = logging.getLogger(__name__)


class Curriculum:
    """Levels of instances (a map size, a team size, a layout, or a mixture of them) with
    promotion on the success rate.

    An episode succeeds when it ends terminated (every agent on its goal) rather than
    truncated. After each promotion the window restarts, so a level is judged on its own
    episodes only. The last level is kept for good. Each level also has an instance layout
    (:attr:`layout`; ``"paper"`` unless given), so a curriculum can mix the paper's corner
    squares with scattered starts and goals. A level may be a mixture
    (:class:`~maif.trainers.config.LevelConfig` with lists of map sizes or layouts, or a share
    of dynamic formations, or a list of team sizes): :attr:`current` then gives its largest
    map size (the env's map) and team size, :attr:`spec` the whole level and :meth:`describe`
    a line naming it for logs.

    Args:
        levels: ``(map_size, num_agents)`` pairs, ``(map_size, num_agents, layout)`` triples,
            or objects with those attributes (``layout``, ``dynamic`` and ``switch_step``
            optional, as :class:`~maif.trainers.config.LevelConfig`), easiest first.
        threshold: promote when the success rate over the last ``window`` episodes exceeds it.
        window: ``K``, episodes in the window (the window must be full to promote).
        judge: ``"train"`` (the paper: the collected episodes of the behaviour policy) or
            ``"eval"`` (the greedy policy's success rate at the trainer's periodic evaluation,
            :meth:`record_eval`; the right judge when exploration itself solves the level, as
            guided exploration does).

    Example:
        >>> from maif.trainers.config import LevelConfig
        >>> cur = Curriculum([(12, 3), LevelConfig([12, 16], 3, dynamic=0.5)], window=1)
        >>> cur.current, cur.describe()
        ((12, 3), 'map 12, 3 agents, layout paper')
        >>> cur.describe(1), cur.levels[1], cur.specs[1].plain
        ('map 12|16, 3 agents, layout paper, 50% dynamic (switch at t=30)', (16, 3), False)
    """

    def __init__(
        self,
        levels: Sequence,
        threshold: float = 0.9,
        window: int = 100,
        level: int = 0,
        judge: str = "train",
    ) -> None:
        #: every level as a :class:`~maif.trainers.config.LevelConfig` (checked)
        self.specs = [self._spec(k, lv) for k, lv in enumerate(levels)]
        if not self.specs:
            raise ValueError("the curriculum needs at least one level")
        #: ``(largest map size, largest team size)`` of each level
        self.levels = [(spec.max_map_size, max(spec.team_sizes)) for spec in self.specs]
        #: the instance layout of each level (:data:`maif.envs.generator.LAYOUTS`, or a list
        #: of them for a mixed level)
        self.layouts = [spec.layout for spec in self.specs]
        if not 0.0 <= threshold <= 1.0:
            raise ValueError(f"curriculum threshold must lie in [0, 1], got {threshold}")
        if window < 1:
            raise ValueError(f"curriculum window must be >= 1, got {window}")
        if judge not in ("train", "eval"):
            raise ValueError(f"curriculum judge must be 'train' or 'eval', got {judge!r}")
        self.judge = judge
        self.threshold = float(threshold)
        self.window = int(window)
        self.level = int(level)
        self._outcomes: deque[bool] = deque(maxlen=self.window)
        self.episodes = 0

    @staticmethod
    def _spec(k: int, level) -> LevelConfig:
        try:
            if isinstance(level, LevelConfig):
                return dataclasses.replace(level)  # a checked copy (fields may have changed)
            if isinstance(level, (tuple, list)):
                if not 2 <= len(level) <= 3:
                    raise ValueError(
                        f"a level is (map_size, num_agents[, layout]), got {tuple(level)!r}"
                    )
                return LevelConfig(level[0], int(level[1]), *level[2:])
            return LevelConfig(
                level.map_size,
                level.num_agents,
                getattr(level, "layout", "paper"),
                getattr(level, "dynamic", 0.0),
                getattr(level, "switch_step", 30),
                getattr(level, "instances", ()),
                getattr(level, "instances_share", 0.5),
            )
        except ValueError as err:
            raise ValueError(f"curriculum level {k}: {err}") from None

    @property
    def current(self) -> tuple[int, int]:
        """``(map_size, num_agents)`` of the current level (its largest map size and team size
        when it has several; :attr:`spec` has all of them)."""
        return self.levels[self.level]

    @property
    def spec(self) -> LevelConfig:
        """The current level as a :class:`~maif.trainers.config.LevelConfig` (map sizes,
        layouts, dynamic share)."""
        return self.specs[self.level]

    @property
    def layout(self) -> str | list[str]:
        """The instance layout of the current level (``"paper"`` or ``"scattered"``, or a list
        of them for a mixed level)."""
        return self.layouts[self.level]

    def describe(self, level: int | None = None) -> str:
        """One line naming a level (default: the current one), e.g. for logs."""
        return self.specs[self.level if level is None else level].describe()

    @property
    def success_rate(self) -> float:
        """Success rate over the episodes in the window (``nan`` if none)."""
        return sum(self._outcomes) / len(self._outcomes) if self._outcomes else float("nan")

    def record(self, terminated: torch.Tensor, done: torch.Tensor) -> bool:
        """Record finished episodes; returns ``True`` when this promoted to the next level.

        Args:
            terminated: ``[...]`` bool ``("next", "terminated")`` flags of collected steps.
            done: ``[...]`` bool ``("next", "done")`` flags of the same steps.
        """
        ended = done.reshape(-1)
        outcomes = terminated.reshape(-1)[ended].tolist()
        self._outcomes.extend(outcomes)
        self.episodes += len(outcomes)
        if (
            self.judge == "train"
            and len(self._outcomes) == self.window
            and self.success_rate > self.threshold
        ):
            return self._promote()
        return False

    def record_eval(self, success_rate: float) -> bool:
        """With ``judge="eval"``: promote when a greedy evaluation's success rate exceeds the
        threshold; returns ``True`` when this promoted."""
        if self.judge == "eval" and success_rate > self.threshold:
            return self._promote()
        return False

    def _promote(self) -> bool:
        if self.level + 1 >= len(self.levels):
            return False
        self.level += 1
        self._outcomes.clear()
        logger.info("curriculum: promoted to level %d: %s", self.level, self.describe())
        return True

    def state_dict(self) -> dict:
        return {"level": self.level, "outcomes": list(self._outcomes), "episodes": self.episodes}

    def load_state_dict(self, state: dict) -> None:
        if not 0 <= state["level"] < len(self.levels):
            raise ValueError(
                f"checkpointed curriculum level {state['level']} does not exist in a curriculum "
                f"of {len(self.levels)} levels"
            )
        self.level = int(state["level"])
        self._outcomes = deque(state["outcomes"], maxlen=self.window)
        self.episodes = int(state["episodes"])
