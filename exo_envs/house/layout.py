"""House layouts for ``HouseNav``: rooms, corridors, furniture and a navigation graph.

A :class:`HouseLayout` is a map drawn as text, one character per grid cell:

* ``#``: a wall cell;
* a lowercase letter ``a``-``z``: floor of the room with that letter (each letter has its
  own wall and floor textures and its own lighting);
* ``.``: corridor floor;
* an uppercase letter: a viewpoint standing on the floor of that letter's room, and ``*``
  a viewpoint in a corridor;
* a digit ``0``-``9``: a furniture block in style ``0``-``9`` (solid, like a wall cell).

The viewpoints are the navigation graph's nodes, numbered in reading order. A compass
move from a viewpoint goes to the first viewpoint met walking straight that way over
floor; where a wall or furniture comes first there is no neighbour and the move is a
no-op. :func:`generate_house` draws a random house of rooms and corridors in this format.

Example:
    >>> layout = HouseLayout.from_rows([
    ...     "#########",
    ...     "#aaa#bbb#",
    ...     "#aAa*bBb#",
    ...     "#aaa#bbb#",
    ...     "#########",
    ... ])
    >>> layout.num_viewpoints, layout.transitions[0].tolist()  # north, south, west, east
    (3, [0, 0, 0, 1])
"""

from __future__ import annotations

import string
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from exo_envs.grid import MOVE_DELTAS, reachable_states
from exo_envs.validation import check_int

MOVE_NAMES = ("north", "south", "west", "east")
"""The compass moves, in the order of :data:`exo_envs.grid.MOVE_DELTAS` (up, down, ...)."""

WALL, CORRIDOR, CORRIDOR_VIEWPOINT = "#", ".", "*"
ROOM_LETTERS = string.ascii_lowercase
NUM_REGIONS = 1 + len(ROOM_LETTERS)
"""Floor regions: 0 is the corridor, ``1 + i`` the room with letter ``ROOM_LETTERS[i]``."""
NUM_FURNITURE_STYLES = 10

MAX_ROOMS = len(ROOM_LETTERS)
SLOT_POINTS = 3  # a room spans 2 or 3 lattice points per axis of its 3x3 slot
SLOT_PITCH = SLOT_POINTS + 1  # one lattice point of corridor between neighbouring slots
PATCH = 3  # cells per lattice point along each axis; the viewpoint is the middle cell
LOOP_DOOR_PROB = 0.3
MAX_FURNITURE_PER_ROOM = 3


@dataclass(frozen=True)
class HouseLayout:
    """A house map and its navigation graph (see the module docstring for the format).

    Attributes:
        rows: the map, one string per row, all the same length.
    """

    rows: tuple[str, ...]

    def __post_init__(self) -> None:
        if not self.rows:
            raise ValueError("a house layout needs at least one row")
        widths = {len(row) for row in self.rows}
        if len(widths) != 1:
            raise ValueError(f"house layout rows must all have the same length, got {widths}")
        allowed = set(WALL + CORRIDOR + CORRIDOR_VIEWPOINT + string.ascii_letters + string.digits)
        unknown = set("".join(self.rows)) - allowed
        if unknown:
            raise ValueError(
                f"house layout has unknown characters {sorted(unknown)}; use '#' wall, "
                "'a'-'z' room floor, '.' corridor, 'A'-'Z' or '*' viewpoint, '0'-'9' furniture"
            )
        if self.num_viewpoints == 0:
            raise ValueError(
                "house layout has no viewpoints (no rooms); mark them with 'A'-'Z' or '*'"
            )
        reached = reachable_states(self.transitions, 0)
        if len(reached) < self.num_viewpoints:
            cut = sorted(set(range(self.num_viewpoints)) - set(reached.tolist()))
            cells = [tuple(int(v) for v in self.viewpoints[i]) for i in cut[:5]]
            raise ValueError(
                f"the navigation graph is disconnected: viewpoints {cut} (cells {cells}...) "
                "cannot be reached from viewpoint 0; join viewpoints by straight lines of floor"
            )

    @classmethod
    def from_rows(cls, rows: Sequence[str]) -> HouseLayout:
        """Parse a map drawn as rows of text (see the module docstring)."""
        if isinstance(rows, str) or not all(isinstance(row, str) for row in rows):
            raise TypeError(f"house layout must be a list of strings, got {rows!r}")
        return cls(tuple(rows))

    @property
    def shape(self) -> tuple[int, int]:
        return len(self.rows), len(self.rows[0])

    @cached_property
    def chars(self) -> np.ndarray:
        """``<U1[H, W]``: the map as a character array."""
        return np.array([list(row) for row in self.rows])

    @cached_property
    def solid(self) -> np.ndarray:
        """``bool[H, W]``: True for wall and furniture cells."""
        return (self.chars == WALL) | np.char.isdigit(self.chars)

    @cached_property
    def furniture(self) -> np.ndarray:
        """``int64[H, W]``: the furniture style of each cell, -1 where there is none."""
        digits = np.char.isdigit(self.chars)
        styles = np.full(self.shape, -1, dtype=np.int64)
        styles[digits] = self.chars[digits].astype(np.int64)
        return styles

    @cached_property
    def region(self) -> np.ndarray:
        """``int64[H, W]``: the floor region of each cell (0 corridor, 1 + room index), -1 solid."""
        lookup = {CORRIDOR: 0, CORRIDOR_VIEWPOINT: 0}
        for i, letter in enumerate(ROOM_LETTERS):
            lookup[letter] = lookup[letter.upper()] = 1 + i
        return np.vectorize(lambda ch: lookup.get(ch, -1), otypes=[np.int64])(self.chars)

    @cached_property
    def viewpoints(self) -> np.ndarray:
        """``int64[V, 2]``: the (row, col) cell of each viewpoint, in reading order."""
        marks = np.char.isupper(self.chars) | (self.chars == CORRIDOR_VIEWPOINT)
        return np.argwhere(marks).astype(np.int64)

    @property
    def num_viewpoints(self) -> int:
        return len(self.viewpoints)

    @cached_property
    def transitions(self) -> np.ndarray:
        """``int64[V, 4]``: the viewpoint each compass move leads to (itself where blocked)."""
        ids = np.full(self.shape, -1, dtype=np.int64)
        ids[tuple(self.viewpoints.T)] = np.arange(self.num_viewpoints)
        height, width = self.shape
        table = np.repeat(np.arange(self.num_viewpoints)[:, None], len(MOVE_DELTAS), axis=1)
        for v, (row, col) in enumerate(self.viewpoints):
            for move, (dr, dc) in enumerate(MOVE_DELTAS):
                r, c = row + dr, col + dc
                while 0 <= r < height and 0 <= c < width and not self.solid[r, c]:
                    if ids[r, c] >= 0:
                        table[v, move] = ids[r, c]
                        break
                    r, c = r + dr, c + dc
        return table


def generate_house(num_rooms: int = 5, seed: int = 0) -> HouseLayout:
    """A random house of ``num_rooms`` rooms joined by corridors, fixed by ``seed``.

    Rooms stand on a grid of slots, grown one at a time next to a room already placed, so
    every new room gets a corridor to an older one (a spanning tree); neighbouring rooms
    not yet joined get an extra corridor with probability 0.3, closing loops. Each room
    spans 2 or 3 viewpoints per axis (a 2x2 to 3x3 lattice, three cells apart), always
    through its slot's middle lattice row and column, where the corridors run. Every
    lattice point on a corridor is a viewpoint too, and one to three furniture blocks
    stand against each room's walls, off the lines between viewpoints.

    Example:
        >>> house = generate_house(num_rooms=2, seed=0)
        >>> house.num_viewpoints > 8, house.shape == generate_house(2, seed=0).shape
        (True, True)
    """
    num_rooms = check_int(num_rooms, "num_rooms", low=1, high=MAX_ROOMS)  # a letter each
    seed = check_int(seed, "house_seed")
    rng = np.random.default_rng(seed)

    slots: list[tuple[int, int]] = [(0, 0)]
    links: set[tuple[tuple[int, int], tuple[int, int]]] = set()
    while len(slots) < num_rooms:
        parent = slots[rng.integers(len(slots))]
        dr, dc = MOVE_DELTAS[rng.integers(len(MOVE_DELTAS))]
        child = (parent[0] + int(dr), parent[1] + int(dc))
        if child not in slots:
            slots.append(child)
            links.add((min(parent, child), max(parent, child)))
    for a in slots:
        for b in ((a[0] + 1, a[1]), (a[0], a[1] + 1)):
            if b in slots and (a, b) not in links and rng.random() < LOOP_DOOR_PROB:
                links.add((a, b))
    top, left = min(r for r, _ in slots), min(c for _, c in slots)
    slots = [(r - top, c - left) for r, c in slots]
    links = {((a[0] - top, a[1] - left), (b[0] - top, b[1] - left)) for a, b in links}

    # per room and axis, the first and last lattice point it covers in its slot
    choices = np.array([(0, 1), (1, 2), (0, 2)])
    extents = {slot: (choices[rng.integers(3)], choices[rng.integers(3)]) for slot in slots}
    lattice_rows = SLOT_PITCH * max(r for r, _ in slots) + SLOT_POINTS
    lattice_cols = SLOT_PITCH * max(c for _, c in slots) + SLOT_POINTS
    grid = np.full((PATCH * lattice_rows + 2, PATCH * lattice_cols + 2), WALL)

    def span(point: int) -> slice:  # the cells of a lattice coordinate, inside the border
        return slice(1 + PATCH * point, 1 + PATCH * (point + 1))

    def mid(point: int) -> int:  # the cell of its viewpoint
        return 1 + PATCH * point + PATCH // 2

    for index, slot in enumerate(slots):
        letter = ROOM_LETTERS[index]
        (r0, r1), (c0, c1) = extents[slot]
        for lr in range(SLOT_PITCH * slot[0] + r0, SLOT_PITCH * slot[0] + r1 + 1):
            for lc in range(SLOT_PITCH * slot[1] + c0, SLOT_PITCH * slot[1] + c1 + 1):
                grid[span(lr), span(lc)] = letter
                grid[mid(lr), mid(lc)] = letter.upper()

    middle = SLOT_POINTS // 2
    for a, b in sorted(links):
        vertical = a[1] == b[1]
        axis = 0 if vertical else 1
        start = SLOT_PITCH * a[axis] + extents[a][axis][1] + 1
        stop = SLOT_PITCH * b[axis] + extents[b][axis][0]
        across = SLOT_PITCH * a[1 - axis] + middle  # the middle lattice line it runs along
        for step in range(start, stop):
            if vertical:
                grid[span(step), mid(across)] = CORRIDOR
                grid[mid(step), mid(across)] = CORRIDOR_VIEWPOINT
            else:
                grid[mid(across), span(step)] = CORRIDOR
                grid[mid(across), mid(step)] = CORRIDOR_VIEWPOINT

    on_line = 1 + PATCH // 2  # cells on the lines between viewpoints, modulo PATCH
    off_lines = (np.arange(grid.shape[0]) % PATCH != on_line)[:, None] & (
        np.arange(grid.shape[1]) % PATCH != on_line
    )[None, :]
    walled = np.zeros(grid.shape, dtype=bool)
    walled[1:-1, 1:-1] = (
        (grid[:-2, 1:-1] == WALL)
        | (grid[2:, 1:-1] == WALL)
        | (grid[1:-1, :-2] == WALL)
        | (grid[1:-1, 2:] == WALL)
    )
    for letter in ROOM_LETTERS[:num_rooms]:
        spots = np.argwhere((grid == letter) & off_lines & walled)
        count = int(rng.integers(1, MAX_FURNITURE_PER_ROOM + 1))
        for r, c in spots[rng.permutation(len(spots))[:count]]:
            grid[r, c] = str(rng.integers(NUM_FURNITURE_STYLES))
    return HouseLayout(tuple("".join(row) for row in grid))
