"""The MAiF environment: instance generation (and mixtures), BFS maps, dynamics, ``MAiFEnv``
and transforms."""

from __future__ import annotations

from maif.envs.bfs import direction_maps, distance_maps
from maif.envs.dynamics import ACTION_DELTAS, resolve_moves
from maif.envs.generator import InstanceGenerator
from maif.envs.grid import instances_from_maps, parse_actions, parse_map, render_map
from maif.envs.gym_view import MAiFGymEnv, register_envs
from maif.envs.maif_env import MAiFEnv
from maif.envs.mixture import InstanceMixture
from maif.envs.pool import InstancePool
from maif.envs.render import render_env, render_frame, rollout_frames
from maif.envs.transforms import (
    PreferenceTransform,
    ProgressBonus,
    ShortestPathShaping,
    StillCounter,
    find_shaping,
    preference_low,
)

__all__ = [
    "ACTION_DELTAS",
    "InstanceGenerator",
    "InstanceMixture",
    "InstancePool",
    "MAiFEnv",
    "MAiFGymEnv",
    "PreferenceTransform",
    "ProgressBonus",
    "ShortestPathShaping",
    "StillCounter",
    "direction_maps",
    "distance_maps",
    "find_shaping",
    "instances_from_maps",
    "parse_actions",
    "parse_map",
    "preference_low",
    "register_envs",
    "render_env",
    "render_frame",
    "render_map",
    "resolve_moves",
    "rollout_frames",
]
