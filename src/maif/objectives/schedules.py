"""Scalar schedules and the homotopy schedule of the MFC-EQ loss.

A schedule maps a step count to a value. :class:`ScheduledParameter` writes a schedule's value
into a scalar buffer of a module (the loss's ``zeta``, an exploration module's ``beta`` or
``epsilon``) each time the trainer calls :meth:`ScheduledParameter.step`.
:class:`HomotopySchedule` is the paper's homotopy path: ``zeta`` goes from 0 to 1.
"""

from __future__ import annotations

import math
from typing import Literal

import torch
from torch import nn

__all__ = [
    "LinearSchedule",
    "ExponentialSchedule",
    "CosineSchedule",
    "make_schedule",
    "ScheduledParameter",
    "HomotopySchedule",
]


class LinearSchedule:
    """``start -> end`` linearly over ``num_steps`` steps, then constant.

    Example:
        >>> s = LinearSchedule(0.0, 1.0, 4)
        >>> [s(t) for t in (0, 2, 4, 9)]
        [0.0, 0.5, 1.0, 1.0]
    """

    def __init__(self, start: float, end: float, num_steps: int) -> None:
        if num_steps < 0:
            raise ValueError(f"num_steps must be >= 0, got {num_steps}")
        self.start, self.end, self.num_steps = float(start), float(end), int(num_steps)

    def _frac(self, step: int) -> float:
        if self.num_steps == 0:
            return 1.0
        return min(max(step, 0), self.num_steps) / self.num_steps

    def __call__(self, step: int) -> float:
        return self.start + (self.end - self.start) * self._frac(step)


class ExponentialSchedule(LinearSchedule):
    """Geometric interpolation ``start * (end/start)^(t/num_steps)``; both must be > 0.

    Example:
        >>> s = ExponentialSchedule(1.0, 100.0, 2)
        >>> [round(s(t), 6) for t in (0, 1, 2, 3)]
        [1.0, 10.0, 100.0, 100.0]
    """

    def __init__(self, start: float, end: float, num_steps: int) -> None:
        if start <= 0 or end <= 0:
            raise ValueError(f"exponential schedule needs start, end > 0, got {start}, {end}")
        super().__init__(start, end, num_steps)

    def __call__(self, step: int) -> float:
        return self.start * (self.end / self.start) ** self._frac(step)


class CosineSchedule(LinearSchedule):
    """Half-cosine ease from ``start`` to ``end``.

    Example:
        >>> s = CosineSchedule(0.0, 1.0, 2)
        >>> [round(s(t), 6) for t in (0, 1, 2)]
        [0.0, 0.5, 1.0]
    """

    def __call__(self, step: int) -> float:
        w = 0.5 * (1 - math.cos(math.pi * self._frac(step)))
        return self.start + (self.end - self.start) * w


_SCHEDULES = {
    "linear": LinearSchedule,
    "exponential": ExponentialSchedule,
    "cosine": CosineSchedule,
}


def make_schedule(
    kind: Literal["linear", "exponential", "cosine", "constant"],
    start: float,
    end: float,
    num_steps: int,
) -> LinearSchedule:
    """Build a schedule by name (``"constant"`` holds ``start``)."""
    if kind == "constant":
        return LinearSchedule(start, start, 0)
    if kind not in _SCHEDULES:
        raise ValueError(f"unknown schedule kind {kind!r}; choose from {sorted(_SCHEDULES)}")
    return _SCHEDULES[kind](start, end, num_steps)


class ScheduledParameter:
    """Steps a scalar buffer ``module.<name>`` along a schedule.

    Args:
        module: owner of the buffer.
        name: buffer name (a 0-d tensor, updated in place so references stay valid).
        schedule: the step -> value map.

    Example:
        >>> m = torch.nn.Module()
        >>> m.register_buffer("beta", torch.tensor(1.0))
        >>> sp = ScheduledParameter(m, "beta", ExponentialSchedule(1.0, 4.0, 2))
        >>> sp.step(); float(m.beta)
        2.0
    """

    def __init__(self, module: nn.Module, name: str, schedule: LinearSchedule) -> None:
        value = getattr(module, name, None)
        if not isinstance(value, torch.Tensor) or value.numel() != 1:
            raise ValueError(f"{type(module).__name__}.{name} must be a scalar tensor buffer")
        self.module, self.name, self.schedule = module, name, schedule
        self.step_count = 0
        self._write()

    def _write(self) -> None:
        buf = getattr(self.module, self.name)
        with torch.no_grad():
            buf.fill_(self.schedule(self.step_count))

    @property
    def value(self) -> float:
        return float(getattr(self.module, self.name))

    def step(self, n: int = 1) -> None:
        """Advance ``n`` steps and write the new value."""
        self.step_count += int(n)
        self._write()

    def state_dict(self) -> dict[str, int]:
        return {"step_count": self.step_count}

    def load_state_dict(self, state: dict[str, int]) -> None:
        self.step_count = int(state["step_count"])
        self._write()


class HomotopySchedule(ScheduledParameter):
    """The homotopy path of ``L = (1 - zeta) L_A + zeta L_B``: ``zeta`` from 0 to 1.

    Args:
        loss: a loss with a scalar ``zeta`` buffer (e.g. ``EnvelopeMeanFieldLoss``).
        num_steps: steps (trainer updates) to reach ``end``.

    Keyword Args:
        start: initial ``zeta`` (0 in the paper).
        end: final ``zeta`` (1 in the paper).
        kind: interpolation.

    Example:
        >>> m = torch.nn.Module(); m.register_buffer("zeta", torch.tensor(0.0))
        >>> h = HomotopySchedule(m, 10)
        >>> h.step(5); h.value
        0.5
    """

    def __init__(
        self,
        loss: nn.Module,
        num_steps: int,
        *,
        start: float = 0.0,
        end: float = 1.0,
        kind: Literal["linear", "exponential", "cosine"] = "linear",
    ) -> None:
        if not (0.0 <= start <= 1.0 and 0.0 <= end <= 1.0):
            raise ValueError(f"zeta must stay in [0, 1], got start={start}, end={end}")
        super().__init__(loss, "zeta", make_schedule(kind, start, end, num_steps))
