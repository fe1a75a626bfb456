"""Rendering of the distractor-arm scene: room geometry, cameras, arm kinematics, frames.

World coordinates are metres: ``x`` to the right as the front camera sees it, ``y`` away
from the front camera, ``z`` up, with the bench top at ``z = 0``. The arm stands at the
back of the bench; the 3x3 grid of cells lies in front of it; behind the bench people
walk in front of the back wall, which carries the TV and the streamer lights.

Everything static (room, bench, grid, the fixed parts of each distractor) is drawn once
per camera into a background, and the arm once per cell into a masked sprite, so a frame
is a copy, a few OpenCV calls for the moving distractors and one masked blit.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

if TYPE_CHECKING:
    from exo_envs.arm.distractors import Distractor

CAMERAS = ("front", "top", "both")
"""Values of the ``camera`` argument; ``"both"`` puts the front and top views side by side."""

MIN_IMAGE_SIZE = 32
"""Below this many pixels a side the arm's links merge into a blob."""

# ---------------------------------------------------------------- room geometry (metres)
CELL_SIZE = 0.25
GRID_CENTRE = (0.0, 1.5)
BENCH_FRONT_Y, BENCH_BACK_Y = 1.0, 2.15
WALL_Y = 2.7
WALL_TOP_Z = 2.3
EFFECTOR_HEIGHT = 0.05
"""The end effector's constant height above the bench."""

WALL_RGB = (178, 168, 150)
FLOOR_RGB = (96, 84, 72)
BENCH_RGB = (112, 122, 138)
GRID_RGB = (150, 160, 176)
BARRIER_RGB = (200, 40, 40)
ARM_RGB = (255, 150, 20)
ARM_OUTLINE_RGB = (30, 24, 18)
JOINT_RGB = (60, 62, 70)
GRIPPER_RGB = (225, 225, 230)
SHADOW_RGB = (78, 86, 98)

SHIFT = 4
"""Fractional bits of the fixed-point pixel coordinates handed to OpenCV (1/16 pixel)."""
ONE = 1 << SHIFT


def fixed(uv: np.ndarray) -> np.ndarray:
    """Pixel coordinates as OpenCV's fixed-point integers (``shift=SHIFT``)."""
    return np.round(np.asarray(uv) * ONE).astype(np.int64)


def cell_centre(row: int, col: int) -> np.ndarray:
    """The end effector's target for grid cell ``(row, col)``: row 0 is the back row."""
    x = GRID_CENTRE[0] + (col - 1) * CELL_SIZE
    y = GRID_CENTRE[1] + (1 - row) * CELL_SIZE
    return np.array([x, y, EFFECTOR_HEIGHT])


# ---------------------------------------------------------------- cameras
@dataclass(frozen=True, eq=False)
class Camera:
    """A pinhole camera: world points to pixel coordinates of a square image.

    Attributes:
        name: ``"front"`` or ``"top"``.
        size: the image side in pixels.
        position: the optical centre in world coordinates.
        axes: rows are the world directions of image right, image down and the view.
        focal: focal length in pixels.
        centre: the principal point ``(u, v)`` in pixels.
        occlusion_row: image rows from here down show the bench, which hides whatever
            stands behind it (the full height for the top camera).
    """

    name: str
    size: int
    position: np.ndarray
    axes: np.ndarray
    focal: float
    centre: tuple[float, float]
    occlusion_row: int

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(uv, depth)`` of world points ``float[..., 3]``: pixels and view distance."""
        local = (np.asarray(points, dtype=float) - self.position) @ self.axes.T
        depth = local[..., 2]
        uv = self.focal * local[..., :2] / depth[..., None] + np.asarray(self.centre)
        return uv, depth

    def scale(self, depth: np.ndarray | float) -> np.ndarray | float:
        """Pixels per metre at view distance ``depth``."""
        return self.focal / depth


def make_camera(name: str, size: int) -> Camera:
    """The ``"front"`` camera (level, lens shifted down to the bench) or the ``"top"`` one."""
    if name == "front":
        position = np.array([0.0, 0.3, 1.35])
        axes = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
        camera = Camera(name, size, position, axes, 0.52 * size, (size / 2, 0.19 * size), size)
        (_, row), _ = camera.project(np.array([0.0, BENCH_BACK_Y, 0.0]))
        return Camera(name, size, position, axes, camera.focal, camera.centre, int(row))
    if name == "top":
        position = np.array([0.0, 1.95, 3.0])
        axes = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
        return Camera(name, size, position, axes, 1.6 * size, (size / 2, size / 2), size)
    raise ValueError(f"camera must be one of ('front', 'top'), got {name!r}")


# ---------------------------------------------------------------- arm kinematics
@dataclass(frozen=True)
class ArmKinematics:
    """A four-link arm: a yawing column, shoulder and elbow pitch, a vertical wrist link.

    ``joint_angles`` solves the inverse kinematics (elbow up) for an end-effector target;
    ``joint_positions`` is the forward kinematics of those angles.
    """

    base: tuple[float, float] = (0.0, 2.0)
    column: float = 0.35
    upper: float = 0.45
    fore: float = 0.45
    wrist: float = 0.12

    def joint_angles(self, target: np.ndarray) -> tuple[float, float, float]:
        """``(yaw, shoulder, elbow)`` in radians that put the end effector at ``target``.

        Yaw is measured from the arm's forward direction (towards the front camera),
        shoulder from the horizontal, elbow relative to the upper arm (negative: bent down).
        """
        dx, dy = target[0] - self.base[0], self.base[1] - target[1]
        reach = float(np.hypot(dx, dy))
        rise = target[2] + self.wrist - self.column
        distance = float(np.hypot(reach, rise))
        if not abs(self.upper - self.fore) <= distance <= self.upper + self.fore:
            raise ValueError(f"target {tuple(target)} is out of the arm's reach")
        cos_elbow = (distance**2 - self.upper**2 - self.fore**2) / (2 * self.upper * self.fore)
        bend = float(np.arccos(np.clip(cos_elbow, -1.0, 1.0)))
        shoulder = np.arctan2(rise, reach) + np.arctan2(
            self.fore * np.sin(bend), self.upper + self.fore * np.cos(bend)
        )
        return float(np.arctan2(dx, dy)), float(shoulder), -bend

    def joint_positions(self, angles: tuple[float, float, float]) -> np.ndarray:
        """``float[5, 3]``: column foot, shoulder, elbow, wrist and end effector."""
        yaw, shoulder, elbow = angles
        heading = np.array([np.sin(yaw), -np.cos(yaw), 0.0])
        up = np.array([0.0, 0.0, 1.0])
        foot = np.array([self.base[0], self.base[1], 0.0])
        shoulder_at = foot + self.column * up
        elbow_at = shoulder_at + self.upper * (np.cos(shoulder) * heading + np.sin(shoulder) * up)
        pitch = shoulder + elbow
        wrist_at = elbow_at + self.fore * (np.cos(pitch) * heading + np.sin(pitch) * up)
        return np.stack([foot, shoulder_at, elbow_at, wrist_at, wrist_at - self.wrist * up])


# ---------------------------------------------------------------- static drawing
def draw_room(
    canvas: np.ndarray,
    camera: Camera,
    cells: Sequence[tuple[int, int]],
    walls: Iterable[tuple[int, int]],
) -> None:
    """Wall, floor, bench, the grid's cell outlines and its barriers, into ``canvas``."""
    far = 6.0
    canvas[:] = WALL_RGB if camera.name == "front" else FLOOR_RGB
    if camera.name == "top":
        fill_quad(
            canvas,
            camera,
            [(-far, WALL_Y, 0), (far, WALL_Y, 0), (far, 9, 0), (-far, 9, 0)],
            WALL_RGB,
        )
    bench = [
        (-far, BENCH_FRONT_Y, 0),
        (far, BENCH_FRONT_Y, 0),
        (far, BENCH_BACK_Y, 0),
        (-far, BENCH_BACK_Y, 0),
    ]
    fill_quad(canvas, camera, bench, BENCH_RGB)
    half = CELL_SIZE / 2
    corners = np.array([(-half, -half), (half, -half), (half, half), (-half, half)])
    thin = max(1, camera.size // 128)
    for row, col in cells:
        centre = cell_centre(row, col)
        square = np.column_stack(
            [centre[0] + corners[:, 0], centre[1] + corners[:, 1], np.zeros(4)]
        )
        uv, _ = camera.project(square)
        cv2.polylines(canvas, [fixed(uv)], True, GRID_RGB, thin, cv2.LINE_AA, SHIFT)
    for a, b in walls:
        ca, cb = cell_centre(*cells[a]), cell_centre(*cells[b])
        mid, along = (ca + cb) / 2, (cb - ca) / CELL_SIZE
        across = np.array([-along[1], along[0], 0.0]) * half
        ends = np.stack([mid - across, mid + across])
        ends[:, 2] = 0.0
        uv, depth = camera.project(ends)
        width = max(1, round(0.02 * camera.scale(depth.mean())))
        cv2.line(canvas, *map(tuple, fixed(uv)), BARRIER_RGB, width, cv2.LINE_AA, SHIFT)


def fill_quad(canvas: np.ndarray, camera: Camera, corners: Any, rgb: tuple[int, int, int]) -> None:
    """Fill the projection of a planar polygon given by its world corners."""
    uv, _ = camera.project(np.asarray(corners, dtype=float))
    cv2.fillPoly(canvas, [fixed(uv)], rgb, cv2.LINE_AA, SHIFT)


# ---------------------------------------------------------------- the arm
@dataclass(frozen=True, eq=False)
class Sprite:
    """Pixels drawn once and pasted through a mask at a fixed place of every frame."""

    row: int
    col: int
    pixels: np.ndarray
    mask: np.ndarray

    @classmethod
    def from_drawing(cls, drawn: np.ndarray, background: np.ndarray) -> Sprite | None:
        """The pixels where ``drawn`` differs from ``background``, cropped to their box.

        ``None`` when they do not differ (what was drawn fell outside the image).
        """
        changed = np.any(drawn != background, axis=2)
        if not changed.any():
            return None
        rows, cols = np.flatnonzero(changed.any(axis=1)), np.flatnonzero(changed.any(axis=0))
        r0, r1, c0, c1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
        mask = changed[r0:r1, c0:c1].astype(np.uint8)
        return cls(int(r0), int(c0), drawn[r0:r1, c0:c1].copy(), mask)

    def paste(self, canvas: np.ndarray) -> None:
        height, width = self.mask.shape
        roi = canvas[self.row : self.row + height, self.col : self.col + width]
        cv2.copyTo(self.pixels, self.mask, roi)


def draw_arm(canvas: np.ndarray, camera: Camera, joints: np.ndarray) -> None:
    """The arm with joints ``float[5, 3]`` (see :meth:`ArmKinematics.joint_positions`).

    Links are outlined capsules, painted back to front; the end effector casts a shadow
    straight down on the bench.
    """
    foot, shoulder, elbow, wrist, effector = joints
    shadow = effector * np.array([1.0, 1.0, 0.0])
    _disc_on_bench(canvas, camera, shadow, 0.07, SHADOW_RGB)
    _disc_on_bench(canvas, camera, foot, 0.11, JOINT_RGB)
    # (start, end, radius, colour); a sphere is a link of zero length
    parts = [
        (foot, shoulder, 0.06, JOINT_RGB),
        (shoulder, elbow, 0.045, ARM_RGB),
        (elbow, wrist, 0.04, ARM_RGB),
        (wrist, effector, 0.025, GRIPPER_RGB),
        (shoulder, shoulder, 0.06, JOINT_RGB),
        (elbow, elbow, 0.05, JOINT_RGB),
        (wrist, wrist, 0.04, JOINT_RGB),
        (effector, effector, 0.035, GRIPPER_RGB),
    ]
    depths = [camera.project((a + b) / 2)[1] for a, b, _, _ in parts]
    for index in np.argsort(depths)[::-1]:
        start, end, radius, rgb = parts[index]
        uv, depth = camera.project(np.stack([start, end]))
        width = max(1.0, 2 * radius * camera.scale(depth.mean()))
        outline = max(1, round(width / 5))
        a, b = map(tuple, fixed(uv))
        cv2.line(canvas, a, b, ARM_OUTLINE_RGB, round(width) + 2 * outline, cv2.LINE_AA, SHIFT)
        cv2.line(canvas, a, b, rgb, max(1, round(width)), cv2.LINE_AA, SHIFT)


def _disc_on_bench(
    canvas: np.ndarray, camera: Camera, centre: np.ndarray, radius: float, rgb: tuple[int, ...]
) -> None:
    ring = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    points = np.column_stack(
        [centre[0] + radius * np.cos(ring), centre[1] + radius * np.sin(ring), np.zeros(24)]
    )
    uv, _ = camera.project(points)
    cv2.fillPoly(canvas, [fixed(uv)], rgb, cv2.LINE_AA, SHIFT)


# ---------------------------------------------------------------- frames
@dataclass(frozen=True, eq=False)
class _Plan:
    """What one camera draws in one distractor arrangement (before or after the shift)."""

    background: np.ndarray
    scene: list[tuple[Distractor, Any]]
    effects: list[tuple[Distractor, Any]]
    arm: list[Sprite]


class ArmRenderer:
    """Frames of the arm scene from one or both cameras, with the given distractors.

    Args:
        image_size: side of each camera's square image.
        camera: ``"front"``, ``"top"`` or ``"both"`` (front left of top).
        distractors: the distractor components, drawn in order; camera effects (lighting,
            jitter) are applied after the arm.
        cells: ``(row, col)`` of each endogenous cell id.
        walls: pairs of cell ids with a barrier between them (drawn on the bench).
        shift: also prepare the arrangement after the distractor shift.
    """

    def __init__(
        self,
        image_size: int,
        camera: str,
        distractors: Sequence[Distractor],
        cells: Sequence[tuple[int, int]],
        walls: Iterable[tuple[int, int]],
        shift: bool = False,
    ) -> None:
        names = ("front", "top") if camera == "both" else (camera,)
        self.cameras = [make_camera(name, image_size) for name in names]
        self.kinematics = ArmKinematics()
        walls = list(walls)
        targets = [cell_centre(row, col) for row, col in cells]
        self.joints = [
            self.kinematics.joint_positions(self.kinematics.joint_angles(t)) for t in targets
        ]
        arrangements = (False, True) if shift else (False,)
        self._plans = [
            {
                shifted: self._plan(cam, distractors, cells, walls, shifted)
                for shifted in arrangements
            }
            for cam in self.cameras
        ]
        self.shape = (image_size, image_size * len(self.cameras), 3)

    def _plan(
        self,
        camera: Camera,
        distractors: Sequence[Distractor],
        cells: Sequence[tuple[int, int]],
        walls: list[tuple[int, int]],
        shifted: bool,
    ) -> _Plan:
        background = np.empty((camera.size, camera.size, 3), dtype=np.uint8)
        draw_room(background, camera, cells, walls)
        scene, effects = [], []
        for distractor in distractors:
            layout = distractor.layout(camera, shifted)
            if layout is None:
                continue
            distractor.draw_static(background, layout)
            (effects if distractor.camera_effect else scene).append((distractor, layout))
        sprites = []
        for joints in self.joints:
            drawn = background.copy()
            draw_arm(drawn, camera, joints)
            sprite = Sprite.from_drawing(drawn, background)
            assert sprite is not None, "every cell of the grid is in view"
            sprites.append(sprite)
        return _Plan(background, scene, effects, sprites)

    def render(self, cell: int, shifted: bool = False) -> np.ndarray:
        """The frame with the end effector at ``cell`` and the distractors as they are now."""
        frames = []
        for plans in self._plans:
            plan = plans[shifted]
            frame = plan.background.copy()
            for distractor, layout in plan.scene:
                distractor.draw(frame, layout)
            plan.arm[cell].paste(frame)
            for distractor, layout in plan.effects:
                distractor.draw(frame, layout)
            frames.append(frame)
        return frames[0] if len(frames) == 1 else np.concatenate(frames, axis=1)
