"""maif: Moving Agents in Formation for TorchRL.

A batched MAiF environment (``maif.envs``), instance and solution sets (``maif.data``),
metrics (``maif.metrics``), the MFC-EQ learner (``maif.modules``, ``maif.objectives``,
``maif.trainers``) and centralized baselines (``maif.planners``).
"""

from __future__ import annotations

__version__ = "0.1.0"
