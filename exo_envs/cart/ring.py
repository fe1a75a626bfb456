"""The periodic cart's ring track: positions, junction jumps and the ring picture.

A cart runs clockwise round the border of a ``(2h + 1) x (2h + 1)`` square, one border
cell per step: ``8h`` positions for half period ``h``. Every ``h`` positions there is a
junction (8 of them); action 1 at a junction jumps to the junction ``jumps[j]`` and then
moves on one cell, anywhere else both actions just move on.

Example:
    >>> ring = Ring(half_period=5)
    >>> ring.num_positions, ring.step(0, 1), ring.step(3, 1), ring.cell(12)
    (40, 31, 4, (2, 10))
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from exo_envs.validation import check_int

NUM_JUNCTIONS = 8
DEFAULT_JUMPS = (6, 5, 0, 1, 6, 3, 4, 3)
"""Junction ``j`` jumps to junction ``DEFAULT_JUMPS[j]`` (the paper's asymmetric table)."""

BACKGROUND, TRACK, JUNCTION, CART = 0, 60, 150, 255
"""Pixel values of the ring picture."""


class Ring:
    """The track of one cart: dynamics on positions and the picture of a position."""

    def __init__(self, half_period: int = 5, jumps: Sequence[int] = DEFAULT_JUMPS) -> None:
        self.half_period = check_int(half_period, "half_period", low=1)
        jumps = tuple(jumps)
        if len(jumps) != NUM_JUNCTIONS:
            raise ValueError(
                f"jumps must name a target junction for each of the {NUM_JUNCTIONS} "
                f"junctions, got {len(jumps)} entries: {jumps}"
            )
        self.jumps = tuple(
            check_int(j, f"jumps[{i}]", 0, NUM_JUNCTIONS - 1) for i, j in enumerate(jumps)
        )
        self.side = 2 * self.half_period
        self.num_positions = 4 * self.side
        self.table = self._table()
        self.cells = np.array([self._cell(p) for p in range(self.num_positions)])
        self.template = self._template()

    def _table(self) -> np.ndarray:
        positions = np.arange(self.num_positions)
        table = np.repeat(((positions + 1) % self.num_positions)[:, None], 2, axis=1)
        junctions = positions[positions % self.half_period == 0]
        targets = np.array(self.jumps)[junctions // self.half_period] * self.half_period
        table[junctions, 1] = (targets + 1) % self.num_positions
        return table.astype(np.int64)

    def step(self, position: int, action: int) -> int:
        """The position after ``action`` from ``position``."""
        return int(self.table[position, action])

    def _cell(self, position: int) -> tuple[int, int]:
        edge, offset = divmod(position, self.side)
        side = self.side
        return [(0, offset), (offset, side), (side, side - offset), (side - offset, 0)][edge]

    def cell(self, position: int) -> tuple[int, int]:
        """The (row, col) of ``position`` in the picture (clockwise from the top left)."""
        row, col = self.cells[position]
        return int(row), int(col)

    def _template(self) -> np.ndarray:
        size = self.side + 1
        picture = np.full((size, size), BACKGROUND, dtype=np.uint8)
        lines = np.arange(0, size, self.half_period)
        picture[lines, :] = TRACK  # the border and the cross through the middle
        picture[:, lines] = TRACK
        junctions = self.cells[:: self.half_period]
        picture[junctions[:, 0], junctions[:, 1]] = JUNCTION
        return picture

    def pictures(self, positions: np.ndarray) -> np.ndarray:
        """``uint8[size, size * len(positions)]``: one ring per cart, side by side."""
        positions = np.asarray(positions, dtype=np.int64)
        size = self.side + 1
        strip = np.tile(self.template, (1, len(positions)))
        rows, cols = self.cells[positions].T
        strip[rows, cols + size * np.arange(len(positions))] = CART
        return strip
