"""Default TensorDict keys of the MFC-EQ modules (the env's keys of DESIGN §3, plus outputs)."""

from __future__ import annotations

from tensordict.utils import NestedKey

__all__ = [
    "ACTION_KEY",
    "ACTION_VALUE_KEY",
    "CHOSEN_VALUE_KEY",
    "GOAL_DISTANCE_KEY",
    "GOAL_KEY",
    "MEAN_ACTION_KEY",
    "OBSERVATION_KEY",
    "POSITION_KEY",
    "PREFERENCE_KEY",
    "RELATIVE_POSITION_KEY",
    "SCALAR_VALUE_KEY",
    "STATE_KEY",
    "STILL_KEY",
]

OBSERVATION_KEY: NestedKey = ("agents", "observation")
RELATIVE_POSITION_KEY: NestedKey = ("agents", "relative_position")
MEAN_ACTION_KEY: NestedKey = ("agents", "mean_action")
ACTION_KEY: NestedKey = ("agents", "action")
PREFERENCE_KEY: NestedKey = "preference"
#: env state for evaluation and behaviour policies, never a network input
POSITION_KEY: NestedKey = ("agents", "position")
GOAL_DISTANCE_KEY: NestedKey = ("agents", "goal_distance")
GOAL_KEY: NestedKey = ("agents", "goal")
#: steps each agent has stayed in its cell (maif.envs.StillCounter)
STILL_KEY: NestedKey = ("agents", "still")
#: written by the modules
STATE_KEY: NestedKey = ("agents", "state_embedding")
ACTION_VALUE_KEY: NestedKey = ("agents", "action_value")
SCALAR_VALUE_KEY: NestedKey = ("agents", "scalar_action_value")
CHOSEN_VALUE_KEY: NestedKey = ("agents", "chosen_action_value")
