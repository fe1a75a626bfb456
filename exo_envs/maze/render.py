"""Rendering of side-by-side mazes from pre-rendered tile atlases.

For each layout and tile size, every possible tile (the maze with its agent in one free
cell) is drawn once with OpenCV and cached; a frame is then one gather per maze and a
concatenation, so rendering costs a memory copy, not drawing. The integer ``grid``
observation is built the same way: a fixed base grid plus one scatter of agent marks.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache

import cv2
import numpy as np

from exo_envs.maze.layout import MazeLayout

FLOOR_RGB = (236, 236, 228)
WALL_RGB = (52, 56, 68)
AGENT_RGB = (220, 40, 40)

GRID_FREE, GRID_WALL, GRID_AGENT = 0, 1, 2
"""Cell codes of the ``grid`` observation. Thin walls are static and not shown in it."""

MIN_TILE_SIZE = 8


def cell_edges(num_cells: int, tile_size: int) -> np.ndarray:
    """Pixel boundaries of ``num_cells`` cells spread over ``tile_size`` pixels."""
    return np.round(np.linspace(0, tile_size, num_cells + 1)).astype(int)


def draw_maze(layout: MazeLayout, tile_size: int) -> np.ndarray:
    """The empty maze as ``uint8[tile_size, tile_size, 3]``: floor, wall cells, thin walls."""
    height, width = layout.shape
    ys, xs = cell_edges(height, tile_size), cell_edges(width, tile_size)
    image = np.empty((tile_size, tile_size, 3), dtype=np.uint8)
    image[:] = FLOOR_RGB
    thickness = max(1, tile_size // 40)
    for r, c in np.argwhere(~layout.free):
        image[ys[r] : ys[r + 1], xs[c] : xs[c + 1]] = WALL_RGB
    for r, c in np.argwhere(layout.wall_right):
        x = xs[c + 1]
        image[ys[r] : ys[r + 1], max(0, x - thickness) : x + thickness] = WALL_RGB
    for r, c in np.argwhere(layout.wall_down):
        y = ys[r + 1]
        image[max(0, y - thickness) : y + thickness, xs[c] : xs[c + 1]] = WALL_RGB
    image[:thickness], image[-thickness:] = WALL_RGB, WALL_RGB
    image[:, :thickness], image[:, -thickness:] = WALL_RGB, WALL_RGB
    return image


@lru_cache(maxsize=32)
def _atlas(drawing: str, tile_size: int) -> np.ndarray:
    layout = MazeLayout.from_drawing(drawing.splitlines())
    height, width = layout.shape
    ys, xs = cell_edges(height, tile_size), cell_edges(width, tile_size)
    background = draw_maze(layout, tile_size)
    atlas = np.repeat(background[None], layout.num_states, axis=0)
    for state, (r, c) in enumerate(layout.cells):
        centre = ((xs[c] + xs[c + 1]) // 2, (ys[r] + ys[r + 1]) // 2)
        radius = max(1, int(0.4 * min(xs[c + 1] - xs[c], ys[r + 1] - ys[r])))
        cv2.circle(atlas[state], centre, radius, AGENT_RGB, thickness=-1, lineType=cv2.LINE_AA)
    atlas.setflags(write=False)
    return atlas


def tile_atlas(layout: MazeLayout, tile_size: int) -> np.ndarray:
    """``uint8[num_states, T, T, 3]``: the maze with its agent in each free cell (cached)."""
    if tile_size < MIN_TILE_SIZE:
        raise ValueError(f"tile_size must be at least {MIN_TILE_SIZE} pixels, got {tile_size}")
    return _atlas(layout.drawing(), tile_size)


class MazeRenderer:
    """Renders a row of mazes, one agent each, as pixels or as an integer grid.

    Example:
        >>> from exo_envs.maze.layout import four_rooms
        >>> renderer = MazeRenderer([four_rooms()] * 3, tile_size=40)
        >>> renderer.pixels(np.array([0, 5, 67])).shape
        (40, 120, 3)
        >>> renderer.grid(np.array([0, 5, 67])).shape
        (11, 33)
    """

    def __init__(self, layouts: Sequence[MazeLayout], tile_size: int) -> None:
        self.layouts = list(layouts)
        self.tile_size = tile_size
        self._atlases = [tile_atlas(layout, tile_size) for layout in self.layouts]
        heights = {layout.shape[0] for layout in self.layouts}
        if len(heights) != 1:
            raise ValueError(f"mazes side by side must share a height, got {sorted(heights)}")
        self._base_grid = np.concatenate(
            [np.where(layout.free, GRID_FREE, GRID_WALL) for layout in self.layouts], axis=1
        ).astype(np.uint8)
        offsets = np.cumsum([0] + [layout.shape[1] for layout in self.layouts[:-1]])
        total_width = self._base_grid.shape[1]
        # flat grid index of the cell of state s in maze m: _grid_index[_state_offset[m] + s]
        self._grid_index = np.concatenate(
            [
                layout.cells[:, 0] * total_width + layout.cells[:, 1] + offset
                for layout, offset in zip(self.layouts, offsets, strict=True)
            ]
        )
        sizes = [layout.num_states for layout in self.layouts]
        self._state_offset = np.cumsum([0, *sizes[:-1]]).astype(np.int64)

    @property
    def pixel_shape(self) -> tuple[int, int, int]:
        return (self.tile_size, self.tile_size * len(self.layouts), 3)

    @property
    def grid_shape(self) -> tuple[int, int]:
        return self._base_grid.shape  # type: ignore[return-value]

    def pixels(self, states: np.ndarray) -> np.ndarray:
        """``uint8[T, T * num_mazes, 3]`` for agents at ``states[i]`` in maze ``i``."""
        return np.concatenate(
            [atlas[state] for atlas, state in zip(self._atlases, states, strict=True)], axis=1
        )

    def grid(self, states: np.ndarray) -> np.ndarray:
        """``uint8[H, W * num_mazes]``: 0 free, 1 wall cell, 2 agent."""
        grid = self._base_grid.copy()
        np.put(grid, self._grid_index[self._state_offset + states], GRID_AGENT)
        return grid
