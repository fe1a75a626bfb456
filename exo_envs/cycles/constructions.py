"""The three tabular Ex-BMDPs where the multi-step inverse objective is not enough.

From "Multistep Inverse Is Not All You Need" (Levine, Stone and Zhang, RLC 2024), each
with 2 actions and a deterministic endogenous transition table ``table[s, a] = s'``:

* ``periodic`` (5 states): from 0, action 0 leads round 0 -> 1 -> 2 -> 0 and action 1
  round 0 -> 3 -> 4 -> 0; elsewhere the action does not matter. Every path returns to 0
  after 3 steps, so the action is forgotten by then at every horizon.
* ``single_prime`` (5 states): ``s -> s + 1 (mod 5)``, except action 1 in state 0 jumps
  to 3 (cycles of 5 and 3).
* ``double_prime`` (10 states): two 5-cycles ``0..4`` and ``5..9``, with action 1
  crossing from 0 to 8 and from 5 to 3.

Example:
    >>> CONSTRUCTIONS["periodic"]().tolist()
    [[1, 3], [2, 2], [0, 0], [4, 4], [0, 0]]
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def periodic() -> np.ndarray:
    """Two 3-cycles through state 0, chosen by the action taken in 0."""
    return np.array([[1, 3], [2, 2], [0, 0], [4, 4], [0, 0]], dtype=np.int64)


def single_prime() -> np.ndarray:
    """A 5-cycle with a shortcut 0 -> 3 under action 1 (a 3-cycle)."""
    table = np.repeat(((np.arange(5) + 1) % 5)[:, None], 2, axis=1)
    table[0, 1] = 3
    return table


def double_prime() -> np.ndarray:
    """Two 5-cycles joined by action 1: 0 -> 8 and 5 -> 3."""
    states = np.arange(10)
    table = np.repeat(((states + 1) % 5 + 5 * (states // 5))[:, None], 2, axis=1)
    table[0, 1], table[5, 1] = 8, 3
    return table


CONSTRUCTIONS: dict[str, Callable[[], np.ndarray]] = {
    "periodic": periodic,
    "single_prime": single_prime,
    "double_prime": double_prime,
}
"""Each construction's transition table by name."""
