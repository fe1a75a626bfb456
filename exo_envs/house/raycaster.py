"""A vectorised raycaster: first-person panoramas of a textured grid map, in numpy.

The map is a grid of cells, each solid (a wall or a block) or floor. Every ray of every
view of many cameras is cast at once by a digital differential analyser (DDA) that steps
all unfinished rays from cell boundary to cell boundary together; then every pixel is
shaded in one batch: walls, floor and ceiling are looked up in texture atlases by array
indexing, lit by the light of the floor region in front of them and dimmed with distance.

Camera pitch is a vertical shear (the horizon moves up or down the image by
``focal * tan(pitch)`` pixels), so every pitch of a camera is a window onto one taller
image rendered once.

Example:
    >>> solid = np.ones((5, 5), dtype=bool)
    >>> solid[1:4, 1:4] = False
    >>> region = np.where(solid, -1, 0)
    >>> textures = np.full((1, 4, 4, 3), 200.0, dtype=np.float32)
    >>> scene = GridScene(solid, np.full((5, 5), -1), region, textures, textures, textures,
    ...                   np.ones((1, 3)))
    >>> views = render_panoramas(scene, np.array([[2.5, 2.5]]), (-30.0, 0.0, 30.0), 16)
    >>> views.shape, views.dtype
    ((1, 3, 12, 16, 16, 3), dtype('uint8'))
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

FOV_DEG = 60.0
"""Horizontal (and, with square pixels, vertical) field of view of a square view."""
WALL_HEIGHT = 1.5
EYE_HEIGHT = 0.75
FOG_DISTANCE = 14.0  # light falls to 1/e at this distance (cells)
SIDE_SHADE = 0.8  # east and west faces are darker, so corners read
CHUNK_PIXELS = 1 << 20  # shade at most this many pixels at a time


@dataclass(frozen=True, eq=False)
class GridScene:
    """A textured grid map: what :func:`render_panoramas` draws.

    Attributes:
        solid: ``bool[H, W]``; True for wall and block cells. The border must be solid.
        face_texture: ``int[H, W]``: the ``wall_textures`` index of a solid cell's faces,
            or -1 for "the wall texture of the region in front" (index = region id).
        region: ``int[H, W]``: the region id of each floor cell (ignored where solid).
        wall_textures: ``float32[N, T, T, 3]`` RGB in 0..255; rows run top to bottom of
            the wall, columns along it (one repeat per cell).
        floor_textures: ``float32[R, T, T, 3]``: one floor texture per region, one repeat
            per cell.
        ceiling_textures: ``float32[R, T, T, 3]``: one ceiling texture per region.
        light: ``float[R, 3]``: RGB light multiplier of each region (walls take the light
            of the region they face).
    """

    solid: np.ndarray
    face_texture: np.ndarray
    region: np.ndarray
    wall_textures: np.ndarray
    floor_textures: np.ndarray
    ceiling_textures: np.ndarray
    light: np.ndarray

    def __post_init__(self) -> None:
        solid = self.solid
        if solid.ndim != 2 or min(solid.shape) < 3:
            raise ValueError(f"solid must be a 2-D grid of at least 3x3, got {solid.shape}")
        if not (solid[0].all() and solid[-1].all() and solid[:, 0].all() and solid[:, -1].all()):
            raise ValueError("the border of the grid must be solid, or rays leave the map")
        for name in ("face_texture", "region"):
            if getattr(self, name).shape != solid.shape:
                raise ValueError(f"{name} must have shape {solid.shape}")
        shapes = {
            a.shape[1:] for a in (self.wall_textures, self.floor_textures, self.ceiling_textures)
        }
        if len(shapes) != 1:
            raise ValueError(f"all textures must have the same (T, T, 3) shape, got {shapes}")

    @cached_property
    def atlas(self) -> np.ndarray:
        """``float32[N + 2R, T, T, 3]``: wall, then floor, then ceiling textures."""
        textures = (self.wall_textures, self.floor_textures, self.ceiling_textures)
        return np.concatenate(textures).astype(np.float32)


def cast_rays(
    scene: GridScene, origin: np.ndarray, direction: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Cast rays to the first solid cell, all at once.

    Args:
        scene: the map.
        origin: ``float[N, 2]`` ray starts as (row, col) in cell units, on floor.
        direction: ``float[N, 2]`` ray directions; distances come out in units of
            ``|direction|`` (pass camera-plane directions for perpendicular distances).

    Returns:
        ``(distance, texture, u, east_west, front_region)``, each of length ``N``: the
        distance to the hit, the wall texture index of the face hit, where along the face
        it was hit (0..1), whether the face looks east or west (the ray crossed a column
        boundary last), and the region id of the floor cell in front of the face.
    """
    direction = np.where(np.abs(direction) < 1e-12, 1e-12, direction)
    cell = np.floor(origin).astype(np.int64)
    step = np.where(direction < 0, -1, 1)
    delta = np.abs(1.0 / direction)
    side = np.where(direction < 0, origin - cell, cell + 1 - origin) * delta
    crossed_row = np.zeros(len(origin), dtype=bool)  # last boundary crossed moving in rows
    active = np.arange(len(origin))
    for _ in range(sum(scene.solid.shape)):
        along_row = side[active, 0] < side[active, 1]
        axis = np.where(along_row, 0, 1)
        cell[active, axis] += step[active, axis]
        side[active, axis] += delta[active, axis]
        crossed_row[active] = along_row
        hit = scene.solid[cell[active, 0], cell[active, 1]]
        active = active[~hit]
        if not active.size:
            break
    axis = np.where(crossed_row, 0, 1)
    rays = np.arange(len(origin))
    distance = side[rays, axis] - delta[rays, axis]
    hit_at = origin + distance[:, None] * direction
    u = np.where(crossed_row, hit_at[:, 1], hit_at[:, 0]) % 1.0
    front = cell.copy()
    front[rays, axis] -= step[rays, axis]
    front_region = scene.region[front[:, 0], front[:, 1]]
    texture = scene.face_texture[cell[:, 0], cell[:, 1]]
    texture = np.where(texture < 0, front_region, texture)
    return distance, texture, u, ~crossed_row, front_region


def render_panoramas(
    scene: GridScene,
    positions: np.ndarray,
    pitches_deg: Sequence[float],
    size: int,
    num_views: int = 12,
) -> np.ndarray:
    """All views of every camera and pitch: ``uint8[P, E, num_views, size, size, 3]``.

    View ``k`` looks at compass heading ``360 * k / num_views`` degrees (0 is north, up
    the rows; 90 is east, along the columns), with a square ``FOV_DEG`` field of view.

    Args:
        scene: the map.
        positions: ``float[P, 2]`` eye positions as (row, col) in cell units.
        pitches_deg: camera pitches; positive looks up (the horizon moves down).
        size: pixel side of each square view.
        num_views: views per panorama, evenly spaced around the compass.
    """
    focal = size / 2 / np.tan(np.radians(FOV_DEG) / 2)
    shifts = np.rint(focal * np.tan(np.radians(np.asarray(pitches_deg, dtype=float))))
    shifts = shifts.astype(np.int64)
    # one tall image holds every pitch: its row j is row j - shifts.max() of the level view
    tall = size + int(shifts.max() - shifts.min())
    # slope of each tall-image row below the eye line: a point at distance d seen on row j
    # is at height EYE_HEIGHT - slope[j] * d
    slope = (np.arange(tall) - shifts.max() + 0.5 - size / 2) / focal
    slope = np.where(slope == 0, 1e-9, slope)

    heading = 2 * np.pi * np.arange(num_views) / num_views
    forward = np.stack([-np.cos(heading), np.sin(heading)], axis=-1)  # (K, 2)
    right = np.stack([np.sin(heading), np.cos(heading)], axis=-1)
    offset = (2 * (np.arange(size) + 0.5) / size - 1) * np.tan(np.radians(FOV_DEG) / 2)
    rays = forward[:, None, :] + offset[None, :, None] * right[:, None, :]  # (K, W, 2)

    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    out = np.empty((len(positions), len(shifts), num_views, size, size, 3), dtype=np.uint8)
    per_camera = num_views * tall * size
    chunk = max(1, CHUNK_PIXELS // per_camera)
    for first in range(0, len(positions), chunk):
        cams = positions[first : first + chunk]
        image = _shade(scene, cams, rays, slope)  # (C, K, tall, W, 3)
        for e, shift in enumerate(shifts):
            top = shifts.max() - shift
            out[first : first + chunk, e] = image[:, :, top : top + size]
    return out


def _shade(scene: GridScene, cams: np.ndarray, rays: np.ndarray, slope: np.ndarray) -> np.ndarray:
    """``uint8[C, K, len(slope), W, 3]``: the tall views of cameras ``cams``."""
    num_cams, (num_views, width, _) = len(cams), rays.shape
    origin = np.repeat(cams, num_views * width, axis=0)
    direction = np.tile(rays.reshape(-1, 2), (num_cams, 1))
    distance, texture, u, east_west, front = (
        a.reshape(num_cams, num_views, 1, width) for a in cast_rays(scene, origin, direction)
    )
    distance, u = distance.astype(np.float32), u.astype(np.float32)
    t = slope[None, None, :, None].astype(np.float32)
    height = EYE_HEIGHT - t * distance  # height on the wall seen by each pixel
    is_wall = (height >= 0) & (height < WALL_HEIGHT)

    # floor below the eye line, ceiling above: where each pixel's ray meets that plane
    plane = np.minimum(np.where(t > 0, EYE_HEIGHT / t, (EYE_HEIGHT - WALL_HEIGHT) / t), distance)
    ray = direction.reshape(num_cams, num_views, 1, width, 2).astype(np.float32)
    point = cams[:, None, None, None, :].astype(np.float32) + plane[..., None] * ray
    rows, cols = scene.solid.shape
    cell_row = np.clip(point[..., 0].astype(np.int64), 0, rows - 1)
    cell_col = np.clip(point[..., 1].astype(np.int64), 0, cols - 1)
    region = np.maximum(scene.region[cell_row, cell_col], 0)

    # one lookup in the atlas of wall, floor and ceiling textures for every pixel
    size = scene.wall_textures.shape[1]
    first_floor = len(scene.wall_textures)
    first_ceiling = first_floor + len(scene.floor_textures)
    plane_texture = np.where(t > 0, first_floor, first_ceiling) + region
    index = np.where(is_wall, texture, plane_texture)
    wall_row = (WALL_HEIGHT - height) * (size / WALL_HEIGHT)
    tex_row = np.where(is_wall, wall_row, (point[..., 0] % 1.0) * size).astype(np.int64)
    tex_col = np.where(is_wall, u * size, (point[..., 1] % 1.0) * size).astype(np.int64)
    np.clip(tex_row, 0, size - 1, out=tex_row)
    np.clip(tex_col, 0, size - 1, out=tex_col)
    lit = np.where(is_wall, front, region)
    shade = np.exp(np.where(is_wall, distance, plane) * np.float32(-1 / FOG_DISTANCE))
    shade *= np.where(is_wall & east_west, np.float32(SIDE_SHADE), np.float32(1.0))
    image = scene.atlas[index, tex_row, tex_col] * scene.light[lit] * shade[..., None]
    return np.minimum(image, 255).astype(np.uint8)
