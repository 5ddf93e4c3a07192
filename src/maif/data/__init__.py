"""Instance sets, solution sets, transition datasets and MovingAI import (DESIGN §2)."""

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
from maif.data.movingai import Scenario, load_movingai, read_map, read_scen
from maif.data.solutions import (
    METRIC_COLUMNS,
    load_solutions,
    make_solution_set,
    save_solutions,
    summarize,
    validate_solution_set,
)
from maif.data.trajectories import TransitionWriter, load_transitions, prefill_buffer

__all__ = [
    "DEFAULT_PREFERENCES",
    "DEMO_KEY",
    "label_preferences",
    "make_demonstrations",
    "replay_plans",
    "transition_keys",
    "METRIC_COLUMNS",
    "Scenario",
    "TransitionWriter",
    "load_instances",
    "load_movingai",
    "load_solutions",
    "load_transitions",
    "make_instance_set",
    "make_solution_set",
    "prefill_buffer",
    "read_map",
    "read_scen",
    "save_instances",
    "save_solutions",
    "summarize",
    "validate_instances",
    "validate_solution_set",
]
