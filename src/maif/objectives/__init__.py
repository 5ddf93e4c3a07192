"""maif.objectives: the envelope mean-field loss, team reductions, preferences and schedules."""

from __future__ import annotations

from maif.objectives.schedules import (
    CosineSchedule,
    ExponentialSchedule,
    HomotopySchedule,
    LinearSchedule,
    ScheduledParameter,
    make_schedule,
)

__all__ = [
    "CosineSchedule",
    "ExponentialSchedule",
    "HomotopySchedule",
    "LinearSchedule",
    "ScheduledParameter",
    "make_schedule",
]
