"""Instance sets, solution sets and MovingAI import (DESIGN §2)."""

from __future__ import annotations

from maif.data.instances import (
    load_instances,
    make_instance_set,
    save_instances,
    validate_instances,
)

__all__ = ["load_instances", "make_instance_set", "save_instances", "validate_instances"]
