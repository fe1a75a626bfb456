"""Grid-world primitives shared by the mazes and the house: compass moves and reachability.

Example:
    >>> import numpy as np
    >>> table = np.array([[1, 0], [2, 0], [2, 2], [3, 3]])  # state 3 is cut off
    >>> reachable_states(table, 0).tolist()
    [0, 1, 2]
"""

from __future__ import annotations

import numpy as np

MOVE_UP, MOVE_DOWN, MOVE_LEFT, MOVE_RIGHT = 0, 1, 2, 3
MOVE_NAMES = ("up", "down", "left", "right")
MOVE_DELTAS = np.array([(-1, 0), (1, 0), (0, -1), (0, 1)], dtype=np.int64)
"""Row and column change of each move, in the order of :data:`MOVE_NAMES`."""
NUM_MOVES = len(MOVE_NAMES)


def reachable_states(table: np.ndarray, start: int) -> np.ndarray:
    """Sorted ids of the states reachable from ``start`` under ``table[state, action]``."""
    seen = np.zeros(len(table), dtype=bool)
    seen[start] = True
    frontier = np.array([start])
    while frontier.size:
        successors = np.unique(table[frontier].ravel())
        frontier = successors[~seen[successors]]
        seen[frontier] = True
    return np.flatnonzero(seen)
