"""The MFC-EQ trainer: configs, builders, curriculum, checkpoints, logging, the learned solver."""

from __future__ import annotations

from maif.trainers.cli import load_config
from maif.trainers.config import TrainConfig
from maif.trainers.curriculum import Curriculum
from maif.trainers.solver import MFCEQSolver, greedy_rollout
from maif.trainers.trainer import HOOK_EVENTS, MFCEQTrainer

__all__ = [
    "Curriculum",
    "HOOK_EVENTS",
    "MFCEQSolver",
    "MFCEQTrainer",
    "TrainConfig",
    "greedy_rollout",
    "load_config",
]
