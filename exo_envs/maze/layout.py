"""Maze layouts and their deterministic dynamics.

A :class:`MazeLayout` is a grid of cells, some blocked (wall cells), with optional
thin walls on the edges between neighbouring cells. Its only job is to say where an
agent goes: :meth:`MazeLayout.transition_table` gives ``next_state[state, move]`` for
every free cell, so stepping any number of agents is one numpy gather.

Two text formats describe layouts:

* **cell grids** (:meth:`MazeLayout.from_cells`): one character per cell, ``#`` for a
  wall cell and ``.`` for a free one; used for the paper's four-room maze;
* **edge drawings** (:meth:`MazeLayout.from_drawing`): the familiar ``+--+`` drawing,
  where ``|`` and ``--`` are thin walls between cells and ``##`` inside a cell blocks it;
  used for the nine 6x6 mazes.

Example:
    >>> layout = MazeLayout.from_cells(["#####", "#...#", "#.#.#", "#####"])
    >>> layout.num_states, layout.state_of(1, 1)
    (5, 0)
    >>> from exo_envs.grid import MOVE_RIGHT
    >>> int(layout.transition_table()[0, MOVE_RIGHT])  # (1,1) -> (1,2)
    1
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from exo_envs.grid import MOVE_DELTAS, NUM_MOVES


@dataclass(frozen=True, eq=False)
class MazeLayout:
    """A grid maze: which cells are free and which neighbouring cells a thin wall separates.

    Attributes:
        name: a short label, used in error messages and documentation.
        free: ``bool[H, W]``, True where the agent may stand.
        wall_right: ``bool[H, W-1]``, True where a wall separates ``(r, c)`` and ``(r, c+1)``.
        wall_down: ``bool[H-1, W]``, True where a wall separates ``(r, c)`` and ``(r+1, c)``.
    """

    name: str
    free: np.ndarray
    wall_right: np.ndarray
    wall_down: np.ndarray

    def __post_init__(self) -> None:
        height, width = self.free.shape
        if self.wall_right.shape != (height, width - 1) or self.wall_down.shape != (
            height - 1,
            width,
        ):
            raise ValueError(
                f"layout {self.name!r}: wall arrays must be ({height}, {width - 1}) and "
                f"({height - 1}, {width}), got {self.wall_right.shape} and {self.wall_down.shape}"
            )
        if not self.free.any():
            raise ValueError(
                f"layout {self.name!r} has no free cell: mark at least one cell '.' so the "
                "agent has somewhere to stand"
            )
        for array in (self.free, self.wall_right, self.wall_down):
            array.setflags(write=False)

    # ----------------------------------------------------------------- parsing
    @classmethod
    def from_cells(cls, rows: Sequence[str], name: str = "cells") -> MazeLayout:
        """Parse a cell grid: ``#`` a wall cell, ``.`` (or space) a free cell."""
        _check_rectangular(rows, name)
        unknown = {ch for row in rows for ch in row} - set("#. ")
        if unknown:
            raise ValueError(
                f"layout {name!r}: unknown characters {sorted(unknown)}; cell grids use "
                "'#' for walls and '.' for free cells"
            )
        free = np.array([[ch != "#" for ch in row] for row in rows], dtype=bool)
        height, width = free.shape
        return cls(
            name,
            free,
            np.zeros((height, width - 1), dtype=bool),
            np.zeros((height - 1, width), dtype=bool),
        )

    @classmethod
    def from_drawing(cls, lines: Sequence[str], name: str = "drawing") -> MazeLayout:
        """Parse a ``+--+`` drawing of ``H`` by ``W`` cells (``2H+1`` lines of ``3W+1`` chars)."""
        _check_rectangular(lines, name)
        if len(lines) % 2 != 1 or len(lines[0]) % 3 != 1 or len(lines) < 3:
            raise ValueError(
                f"layout {name!r}: a drawing of H x W cells has 2H+1 lines of 3W+1 "
                f"characters, got {len(lines)} lines of {len(lines[0])}"
            )
        height, width = len(lines) // 2, len(lines[0]) // 3
        cell_rows = [lines[2 * r + 1] for r in range(height)]
        free = np.array(
            [[row[3 * c + 1 : 3 * c + 3] != "##" for c in range(width)] for row in cell_rows],
            dtype=bool,
        )
        wall_right = np.array(
            [[row[3 * c + 3] != " " for c in range(width - 1)] for row in cell_rows],
            dtype=bool,
        ).reshape(height, width - 1)
        wall_down = np.array(
            [
                [lines[2 * r + 2][3 * c + 1 : 3 * c + 3] != "  " for c in range(width)]
                for r in range(height - 1)
            ],
            dtype=bool,
        ).reshape(height - 1, width)
        return cls(name, free, wall_right, wall_down)

    # -------------------------------------------------------------- geometry
    @property
    def shape(self) -> tuple[int, int]:
        return self.free.shape  # type: ignore[return-value]

    @cached_property
    def cells(self) -> np.ndarray:
        """``int[num_states, 2]``: the (row, col) of every free cell, in row-major order."""
        return np.argwhere(self.free)

    @property
    def num_states(self) -> int:
        return len(self.cells)

    @cached_property
    def _state_grid(self) -> np.ndarray:
        grid = np.full(self.shape, -1, dtype=np.int64)
        grid[self.free] = np.arange(self.num_states)
        return grid

    def state_of(self, row: int, col: int) -> int:
        """The state id of cell ``(row, col)``; raises if it is a wall or off the grid."""
        height, width = self.shape
        if not (0 <= row < height and 0 <= col < width) or not self.free[row, col]:
            raise ValueError(
                f"cell ({row}, {col}) is not a free cell of layout {self.name!r} "
                f"({height}x{width}); free cells are where the layout has '.'"
            )
        return int(self._state_grid[row, col])

    def is_free(self, row: int, col: int) -> bool:
        height, width = self.shape
        return bool(0 <= row < height and 0 <= col < width and self.free[row, col])

    def blocked(self, row: int, col: int, move: int) -> bool:
        """Whether ``move`` from free cell ``(row, col)`` hits a wall (and so is a no-op)."""
        dr, dc = MOVE_DELTAS[move]
        nr, nc = row + dr, col + dc
        if not self.is_free(nr, nc):
            return True
        if dc:
            return bool(self.wall_right[row, min(col, nc)])
        return bool(self.wall_down[min(row, nr), col])

    def transition_table(self) -> np.ndarray:
        """``int64[num_states, 4]``: the state each move leads to (itself if blocked)."""
        return self._transition_table

    @cached_property
    def _transition_table(self) -> np.ndarray:
        table = np.empty((self.num_states, NUM_MOVES), dtype=np.int64)
        for state, (row, col) in enumerate(self.cells):
            for move, (dr, dc) in enumerate(MOVE_DELTAS):
                blocked = self.blocked(row, col, move)
                table[state, move] = state if blocked else self._state_grid[row + dr, col + dc]
        table.setflags(write=False)
        return table

    def drawing(self) -> str:
        """This layout as a ``+--+`` drawing (the format :meth:`from_drawing` reads)."""
        height, width = self.shape
        out = ["+" + "--+" * width]
        for r in range(height):
            row = "|"
            for c in range(width):
                row += "  " if self.free[r, c] else "##"
                row += "|" if c == width - 1 or self.wall_right[r, c] else " "
            out.append(row)
            bottom = "+"
            for c in range(width):
                bottom += ("--" if r == height - 1 or self.wall_down[r, c] else "  ") + "+"
            out.append(bottom)
        return "\n".join(out)


def _check_rectangular(rows: Sequence[str], name: str) -> None:
    if len(rows) == 0 or len({len(row) for row in rows}) != 1 or len(rows[0]) == 0:
        raise ValueError(f"layout {name!r}: rows must be non-empty strings of equal length")


def four_rooms() -> MazeLayout:
    """The paper's four-room maze: 11x11, border walls, wall row and column 5, four doors.

    Doors at (5, 2), (2, 5), (5, 8) and (8, 5) leave 68 reachable cells::

        ###########
        #....#....#
        #.........#
        #....#....#
        #....#....#
        ##.#####.##
        #....#....#
        #....#....#
        #.........#
        #....#....#
        ###########
    """
    grid = np.full((11, 11), ".", dtype="<U1")
    grid[[0, -1], :] = grid[:, [0, -1]] = "#"
    grid[5, :] = grid[:, 5] = "#"
    for row, col in ((5, 2), (2, 5), (5, 8), (8, 5)):
        grid[row, col] = "."
    return MazeLayout.from_cells(["".join(row) for row in grid], name="four_rooms")


# The nine fixed 6x6 mazes of NineMaze-v0 (36 free cells each, thin internal walls).
# They were drawn once by a seeded depth-first maze carver with six extra openings,
# and are kept here verbatim so that they never change between releases.
NINE_MAZE_DRAWINGS: tuple[str, ...] = (
    """
+--+--+--+--+--+--+
|        |        |
+  +  +  +--+--+  +
|           |     |
+--+  +  +  +  +--+
|        |  |     |
+  +--+  +  +--+  +
|  |     |        |
+  +  +--+--+  +  +
|           |     |
+  +--+--+  +--+  +
|        |        |
+--+--+--+--+--+--+""",
    """
+--+--+--+--+--+--+
|              |  |
+  +--+  +--+  +  +
|           |     |
+--+--+  +  +  +  +
|           |     |
+  +--+--+  +  +  +
|  |              |
+  +--+--+--+--+  +
|     |           |
+  +  +  +--+--+--+
|  |              |
+--+--+--+--+--+--+""",
    """
+--+--+--+--+--+--+
|  |        |     |
+  +  +--+  +  +  +
|  |  |        |  |
+  +  +  +  +--+  +
|        |  |     |
+--+--+  +  +  +--+
|     |     |     |
+  +  +  +  +  +  +
|  |  |           |
+  +  +  +--+--+  +
|  |              |
+--+--+--+--+--+--+""",
    """
+--+--+--+--+--+--+
|     |     |     |
+  +  +  +  +  +  +
|  |     |     |  |
+  +  +  +--+--+  +
|              |  |
+  +  +--+--+  +--+
|           |     |
+  +--+  +  +  +  +
|        |  |     |
+--+--+--+  +  +  +
|              |  |
+--+--+--+--+--+--+""",
    """
+--+--+--+--+--+--+
|                 |
+--+--+  +  +--+  +
|  |     |  |     |
+  +  +  +  +--+  +
|  |  |           |
+  +  +--+--+  +  +
|  |  |     |     |
+  +  +  +  +  +  +
|  |     |        |
+  +  +  +--+--+  +
|        |        |
+--+--+--+--+--+--+""",
    """
+--+--+--+--+--+--+
|                 |
+  +--+  +  +--+  +
|                 |
+--+--+--+--+  +  +
|           |     |
+  +--+--+--+--+  +
|  |           |  |
+  +  +--+--+  +  +
|  |           |  |
+  +--+--+  +  +  +
|                 |
+--+--+--+--+--+--+""",
    """
+--+--+--+--+--+--+
|        |        |
+--+--+  +  +--+  +
|     |  |     |  |
+  +--+  +  +  +  +
|     |           |
+  +  +  +  +  +--+
|  |  |  |        |
+  +  +  +  +--+  +
|        |  |     |
+  +--+--+  +  +  +
|           |     |
+--+--+--+--+--+--+""",
    """
+--+--+--+--+--+--+
|  |           |  |
+  +--+  +  +  +  +
|        |        |
+  +--+--+  +  +  +
|        |     |  |
+  +  +  +--+  +  +
|  |  |     |     |
+  +  +  +--+--+  +
|  |     |     |  |
+  +  +--+  +  +  +
|           |     |
+--+--+--+--+--+--+""",
    """
+--+--+--+--+--+--+
|  |        |     |
+  +--+  +  +  +--+
|           |     |
+--+--+  +  +--+  +
|        |        |
+  +--+  +--+--+  +
|           |     |
+  +  +--+  +  +--+
|     |     |     |
+  +  +  +  +  +  +
|  |     |        |
+--+--+--+--+--+--+""",
)


def nine_mazes() -> list[MazeLayout]:
    """The nine fixed 6x6 layouts of NineMaze-v0, in order (index 0 is the controlled maze)."""
    return [
        MazeLayout.from_drawing(text.strip("\n").splitlines(), name=f"nine_maze_{i}")
        for i, text in enumerate(NINE_MAZE_DRAWINGS)
    ]


LAYOUTS = {"four_rooms": four_rooms, "nine_mazes": nine_mazes}
"""Named layout families: each maps to a function returning one layout or a list of them."""
