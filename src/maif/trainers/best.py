"""Keep the best checkpoint by an evaluation metric; stop a run that no longer improves.

Fine-tuning an MFC-EQ model drifts: a leg gains, then loses what it gained while the vector
loss grows (benchmarks/README.md, issue 15's legs), so the checkpoint worth keeping is
rarely the last one. :class:`BestTracker` judges each periodic evaluation on one metric (the
``eval/`` keys the trainer logs, without the prefix; ``heldout/...`` for the fixed
``eval.instances`` sets), tells the trainer when to write ``checkpoints/best.pt`` and, with a
``patience``, when to stop: Stable-Baselines3's ``EvalCallback`` with its
``StopTrainingOnNoModelImprovement``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping

__all__ = ["BestTracker", "METRICS"]

#: the metrics of an evaluation: of the level (``eval.num_episodes`` > 0), of the held-out sets
#: pooled (``heldout/``) and of each (``heldout/NAME/``)
METRICS = ("success_rate", "makespan", "F_avg", "MIX(0.5)")
_LEVEL_SPLITS = re.compile(r"success_rate_(M\d+|paper|scattered)")


class BestTracker:
    """Which evaluation was the best so far on ``metric``, and whether to stop.

    A success rate is maximised, and ties go to the lower ``MIX(0.5)`` of the same group
    (``eval/MIX(0.5)`` for the level's rates, ``eval/heldout/MIX(0.5)`` or
    ``eval/heldout/NAME/MIX(0.5)`` for a held-out one); makespan, ``F_avg`` and ``MIX(0.5)``
    are minimised (an evaluation that solved nothing has none and never improves them).

    Args:
        metric: an evaluation metric without its ``eval/`` prefix, e.g. ``heldout/success_rate``.
        patience: stop after this many evaluations without a new best (0: never).
        heldout: the names of the held-out sets (``eval.instances``), to check ``metric``.
        level_metrics: whether the level's sampled evaluation runs (``eval.num_episodes`` > 0).

    Example:
        >>> best = BestTracker("heldout/success_rate", patience=2, heldout=["v32"])
        >>> best.update({"eval/heldout/success_rate": 0.5, "eval/heldout/MIX(0.5)": 40.0}, 100)
        True
        >>> best.update({"eval/heldout/success_rate": 0.5, "eval/heldout/MIX(0.5)": 38.0}, 200)
        True
        >>> best.update({"eval/heldout/success_rate": 0.4, "eval/heldout/MIX(0.5)": 30.0}, 300)
        False
        >>> best.frames, best.exhausted
        (200, False)
    """

    def __init__(
        self,
        metric: str,
        patience: int = 0,
        heldout: Iterable[str] = (),
        level_metrics: bool = True,
    ) -> None:
        metric = metric.removeprefix("eval/")
        _check_metric(metric, list(heldout), level_metrics)
        if patience < 0:
            raise ValueError(f"eval.patience must be >= 0 (0: never stop), got {patience}")
        self.metric, self.patience = metric, int(patience)
        self.maximize = metric.rsplit("/", 1)[-1].startswith("success_rate")
        group = metric.rsplit("/", 1)[0] + "/" if "/" in metric else ""
        self._tie_key = f"eval/{group}MIX(0.5)" if self.maximize else None
        self.value: float | None = None  # the best evaluation's metric ...
        self.tie: float | None = None  # ... its MIX(0.5) (success rates only) ...
        self.frames: int | None = None  # ... and the frames when it ran
        self.stale = 0  # evaluations since the best

    @property
    def exhausted(self) -> bool:
        """Whether ``patience`` evaluations in a row brought no new best."""
        return self.patience > 0 and self.stale >= self.patience

    def update(self, metrics: Mapping[str, float], frames: int) -> bool:
        """Record one evaluation's ``metrics``; ``True`` when it is the new best."""
        key = f"eval/{self.metric}"
        if key not in metrics and self.maximize:
            known = ", ".join(sorted(k.removeprefix("eval/") for k in metrics))
            raise KeyError(f"eval.best={self.metric!r}: this evaluation has no {key}; has {known}")
        value = metrics.get(key)  # a mean over the solved instances: absent when none was
        tie = metrics.get(self._tie_key, math.inf) if self._tie_key else None
        if value is None or value != value:
            better = False
        elif self.value is None:
            better = True
        elif self.maximize:
            better = value > self.value or (value == self.value and tie < self.tie)
        else:
            better = value < self.value
        if better:
            self.value, self.tie, self.frames, self.stale = float(value), tie, int(frames), 0
        else:
            self.stale += 1
        return better

    def state_dict(self) -> dict:
        return {
            "metric": self.metric,
            "value": self.value,
            "tie": self.tie,
            "frames": self.frames,
            "stale": self.stale,
        }

    def load_state_dict(self, state: Mapping) -> bool:
        """Continue from ``state``; ``False`` (and nothing loaded) when it tracked another
        metric, whose best says nothing about this one."""
        if state.get("metric") != self.metric:
            return False
        self.value, self.tie = state["value"], state["tie"]
        self.frames, self.stale = state["frames"], state["stale"]
        return True

    def __repr__(self) -> str:
        return (
            f"BestTracker(metric={self.metric!r}, value={self.value}, frames={self.frames}, "
            f"stale={self.stale}/{self.patience or 'inf'})"
        )


def _check_metric(metric: str, heldout: list[str], level_metrics: bool) -> None:
    """``ValueError`` naming the metrics an evaluation logs when ``metric`` is none of them."""
    parts = metric.split("/")
    if parts[0] == "heldout":
        if not heldout:
            raise ValueError(f"eval.best={metric!r} reads the held-out sets: set eval.instances")
        ok = (len(parts) == 2 and parts[1] in METRICS) or (
            len(parts) == 3 and parts[1] in heldout and parts[2] in METRICS
        )
    else:
        if not level_metrics:
            raise ValueError(
                f"eval.best={metric!r} reads the level's evaluation, which eval.num_episodes=0 "
                "turns off: use a heldout/ metric or set eval.num_episodes"
            )
        ok = len(parts) == 1 and (parts[0] in METRICS or bool(_LEVEL_SPLITS.fullmatch(metric)))
    if not ok:
        names = [*METRICS, "success_rate_M<agents>", "success_rate_<layout>"]
        names = names if level_metrics else []
        if heldout:
            names += [f"heldout/{m}" for m in METRICS] + [f"heldout/<set>/{m}" for m in METRICS]
            names.append(f"with <set> one of {', '.join(heldout)}")
        known = ", ".join(names)
        raise ValueError(f"eval.best={metric!r} is not an evaluation metric; known: {known}")
