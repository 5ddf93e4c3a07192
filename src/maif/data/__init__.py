"""Instance sets, solution sets and MovingAI import (DESIGN §2)."""

from __future__ import annotations

from maif.data.demonstrations import (
    DEFAULT_PREFERENCES,
    DEMO_KEY,
    label_preferences,
    make_demonstrations,
    replay_plans,
    transition_keys,
)
from maif.data.instances import (
    load_instances,
    make_instance_set,
    save_instances,
    validate_instances,
)

__all__ = [
    "DEFAULT_PREFERENCES",
    "DEMO_KEY",
    "label_preferences",
    "make_demonstrations",
    "replay_plans",
    "transition_keys",
    "METRIC_COLUMNS",
    "load_solutions",
    "make_solution_set",
    "save_solutions",
    "summarize",
    "validate_solution_set",
    "TransitionWriter",
    "load_instances",
    "load_movingai",
    "load_transitions",
    "make_instance_set",
    "prefill_buffer",
    "read_map",
    "read_scen",
    "save_instances",
    "validate_instances",
]
