"""Argument checks shared by every env, wrapper and job: one message style everywhere.

Each check returns the value converted to a plain Python type, or raises naming the
argument, what it got and the allowed range, so that callers validate in one line.

Example:
    >>> check_int(3, "num_exo", low=0)
    3
    >>> check_int(True, "num_exo")
    Traceback (most recent call last):
    ...
    TypeError: num_exo must be an integer, got True of type bool
    >>> check_float(1.5, "stay_prob", low=0.0, high=1.0)
    Traceback (most recent call last):
    ...
    ValueError: stay_prob must be in [0.0, 1.0], got 1.5
"""

from __future__ import annotations

import math
from collections.abc import Collection
from typing import Any

import numpy as np

MAX_NUM_EXO = 1024
"""The most exogenous copies (mazes, carts) and reset actions an env accepts."""
MAX_FRAME_BYTES = 64 << 20
"""The largest pixel observation an env builds (64 MiB: 1,024 NineMaze mazes of
80-pixel tiles take 19 MiB)."""


def check_frame_bytes(shape: tuple[int, ...], settings: str, fix: str) -> None:
    """Refuse ``uint8`` frames of ``shape`` over :data:`MAX_FRAME_BYTES` before anything
    allocates one; ``settings`` names the arguments that made them, ``fix`` what to change.

    Example:
        >>> check_frame_bytes((44, 396, 3), "cell_pixels=4", "use fewer")
        >>> check_frame_bytes((45276, 407484, 3), "cell_pixels=4116", "use fewer")
        Traceback (most recent call last):
        ...
        ValueError: cell_pixels=4116 makes 52784 MiB frames, more than 64 MiB; use fewer
    """
    frame = math.prod(shape)
    if frame > MAX_FRAME_BYTES:
        raise ValueError(
            f"{settings} makes {frame / 2**20:.0f} MiB frames, more than "
            f"{MAX_FRAME_BYTES >> 20} MiB; {fix}"
        )


def _range_text(low: float | None, high: float | None) -> str:
    if low is not None and high is not None:
        return f"in [{low}, {high}]"
    return f">= {low}" if low is not None else f"<= {high}"


def check_int(value: Any, name: str, low: int | None = None, high: int | None = None) -> int:
    """``value`` as an ``int`` (numpy integers accepted, bools refused) within ``[low, high]``.

    Raises:
        TypeError: not an integer.
        ValueError: outside the range.
    """
    if isinstance(value, np.ndarray) and value.shape == () and value.dtype.kind in "iu":
        value = value.item()
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an integer, got {value!r} of type {type(value).__name__}")
    value = int(value)
    if (low is not None and value < low) or (high is not None and value > high):
        raise ValueError(f"{name} must be {_range_text(low, high)}, got {value}")
    return value


def check_float(
    value: Any, name: str, low: float | None = None, high: float | None = None
) -> float:
    """``value`` as a finite ``float`` (ints accepted, bools refused) within ``[low, high]``.

    Raises:
        TypeError: not a real number.
        ValueError: NaN, infinite, or outside the range.
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.number)):
        raise TypeError(f"{name} must be a number, got {value!r} of type {type(value).__name__}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")
    if (low is not None and value < low) or (high is not None and value > high):
        raise ValueError(f"{name} must be {_range_text(low, high)}, got {value}")
    return value


def check_choice(value: Any, name: str, choices: Collection[Any]) -> Any:
    """``value`` if it is one of ``choices``.

    Raises:
        ValueError: not one of them.
    """
    if value not in choices:
        raise ValueError(f"{name} must be one of {tuple(choices)}, got {value!r}")
    return value
