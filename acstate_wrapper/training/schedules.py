"""Schedules of the training loop: values that change with the step, as small objects.

The loop asks each schedule for its value at a step instead of reading fractions of
``TrainConfig`` inline (cf. Stable-Baselines3's ``LinearSchedule``). Schedules that
start when the codebook starts are built at that moment with its step as ``start``.

Example:
    >>> ramp = LinearRamp(start=100, length=50)
    >>> ramp(100), ramp(125), ramp(400)
    (0.0, 0.5, 1.0)
    >>> rate = SettleThenRate(start=100, settle=10, rate=1e-4)
    >>> rate(110), rate(111)
    (0.0, 0.0001)
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class LinearRamp:
    """0 at ``start``, rising linearly to 1 after ``length`` steps (at least 1)."""

    start: int
    length: float

    def __call__(self, step: int) -> float:
        return min(1.0, (step - self.start) / max(1.0, self.length))


@dataclass(frozen=True)
class SettleThenRate:
    """0 for ``settle`` steps after ``start`` (the encoder is frozen while the head
    adapts), then ``rate``."""

    start: int
    settle: float
    rate: float

    def __call__(self, step: int) -> float:
        return self.rate if step - self.start > self.settle else 0.0


@dataclass(frozen=True)
class UntilStep:
    """True up to and including step ``last``, then False."""

    last: float

    def __call__(self, step: int) -> bool:
        return step <= self.last
