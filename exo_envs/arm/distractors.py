"""Exogenous distractors of the arm scene, one small component each.

Every distractor is a temporally correlated process that no action affects. They share
one interface:

* ``params``: a tuple of :class:`DistractorParam` (name, default, range, meaning), the
  keyword arguments its constructor accepts;
* ``reset(rng)`` and ``step(rng)`` move its state, with randomness only from the
  generator passed in (the env's ``np_random``, looked up at call time, never stored);
* ``phase()``: its state as a small float array (the env's ``info["exo_state"]``);
* ``layout(camera, shifted)`` precomputes its pixel geometry for one camera, before or
  after the distribution shift (``None``: not seen by that camera, or removed);
  ``draw_static`` paints its fixed parts once into the background and ``draw`` its
  moving parts into each frame.

Camera effects (``camera_effect = True``: lighting, jitter) act on the whole frame after
the arm is drawn; the others are objects in the room, behind or beside the arm.

Example:
    >>> import numpy as np
    >>> birds = DISTRACTORS["birds"](count=2)
    >>> birds.reset(np.random.default_rng(0))
    >>> birds.phase().shape
    (2,)
    >>> [p.name for p in birds.params]
    ['count', 'period', 'noise']
"""

from __future__ import annotations

import math
import os
import warnings
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, ClassVar

import cv2
import numpy as np

from exo_envs.arm.render import BENCH_RGB, SHIFT, WALL_RGB, WALL_Y, Camera, Sprite, fixed

ParamValue = float | int | str | None
MAX_VIDEO_FRAMES = 300
"""At most this many frames of a user video are read (at construction) and looped."""
VIDEO_SHAPE = (72, 128)
"""Height and width at which video frames are stored before scaling to the screen."""
ONE_PX = 1 << SHIFT
"""One pixel in OpenCV's fixed-point coordinates."""


@dataclass(frozen=True)
class DistractorParam:
    """One setting of a distractor, in the manner of Miniworld's ``DomainParams``.

    Attributes:
        name: the keyword argument.
        default: its value when not given; an int default makes an int setting.
        low: smallest allowed value of a numeric setting; ``None`` for a file-path
            setting (a string or ``None``).
        high: largest allowed value of a numeric setting.
        doc: what it does.
    """

    name: str
    default: ParamValue
    low: float | None = None
    high: float | None = None
    doc: str = ""

    def check(self, value: Any, owner: str) -> ParamValue:
        """``value`` converted to this setting's type, or raise naming the allowed values."""
        label = f"distractor {owner!r} parameter {self.name!r}"
        if self.low is None:
            if value is not None and not isinstance(value, (str, os.PathLike)):
                raise TypeError(f"{label} must be a file path or None, got {value!r}")
            return None if value is None else os.fspath(value)
        integral = isinstance(self.default, int)
        kinds = (int, np.integer) if integral else (int, float, np.integer, np.floating)
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, kinds):
            kind = "an int" if integral else "a number"
            raise TypeError(f"{label} must be {kind} in [{self.low}, {self.high}], got {value!r}")
        if not self.low <= value <= self.high:
            raise ValueError(f"{label} must be in [{self.low}, {self.high}], got {value}")
        return int(value) if integral else float(value)


class Distractor(ABC):
    """A temporally correlated exogenous process with its own drawing (see module doc)."""

    name: ClassVar[str]
    params: ClassVar[tuple[DistractorParam, ...]]
    shift: ClassVar[str]
    """What the distribution shift does to it, in words."""
    camera_effect: ClassVar[bool] = False

    def __init__(self, **values: Any) -> None:
        known = {param.name: param for param in self.params}
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise ValueError(
                f"unknown parameter(s) {unknown} for distractor {self.name!r}; "
                f"its parameters are {sorted(known)}"
            )
        for param in self.params:
            setattr(self, param.name, param.check(values.get(param.name, param.default), self.name))

    @abstractmethod
    def reset(self, rng: np.random.Generator) -> None:
        """Draw a fresh state."""

    @abstractmethod
    def step(self, rng: np.random.Generator) -> None:
        """Move the state on by one env step."""

    @abstractmethod
    def phase(self) -> np.ndarray:
        """The state as ``float64[k]`` (ground truth for evaluation)."""

    def layout(self, camera: Camera, shifted: bool) -> Any | None:
        """Pixel geometry for ``camera``; ``None`` when it is not drawn there."""
        return camera

    def draw_static(self, canvas: np.ndarray, layout: Any) -> None:  # noqa: B027 (optional)
        """Paint the parts that never move into the background (default: none)."""

    @abstractmethod
    def draw(self, canvas: np.ndarray, layout: Any) -> None:
        """Paint the current state into ``canvas`` (``uint8[H, W, 3]``, in place)."""


def _hue_palette(count: int) -> np.ndarray:
    """``uint8[count, 3]``: fully saturated, bright RGB colours of evenly spaced hues."""
    hsv = np.full((1, count, 3), 255, dtype=np.uint8)
    hsv[0, :, 0] = np.arange(count) * 256 // count
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB_FULL)[0]


def _pt(uv: np.ndarray) -> tuple[int, int]:
    return int(uv[0]), int(uv[1])


# ---------------------------------------------------------------- TV
@lru_cache(maxsize=4)
def procedural_video(num_frames: int = 64, shape: tuple[int, int] = VIDEO_SHAPE) -> np.ndarray:
    """A looping built-in video, ``uint8[num_frames, H, W, 3]``: four scenes with cuts.

    Colour plasma, sweeping bars, a bouncing ball and rippling rings, each a quarter of
    the loop; every pattern is periodic in time so the loop has no seam. Deterministic.
    """
    height, width = shape
    t = (np.arange(num_frames) / num_frames)[:, None, None]
    y = np.linspace(0, 1, height)[None, :, None]
    x = np.linspace(0, width / height, width)[None, None, :]
    turn = 2 * np.pi * t
    scene = (np.arange(num_frames) * 4 // num_frames)[:, None, None]
    plasma = np.sin(9 * x + 4 * turn) + np.sin(7 * y - 8 * turn) + np.sin(5 * (x + y) + 4 * turn)
    bars = np.sin(14 * x - 16 * turn + 3 * np.sin(4 * y))
    ball = np.hypot(x - 0.9 - 0.6 * np.sin(8 * turn), y - 0.5 - 0.35 * np.cos(12 * turn))
    rings = np.sin(30 * np.hypot(x - 0.9, y - 0.5) - 24 * turn)
    field = np.select(
        [scene == 0, scene == 1, scene == 2],
        [plasma / 3, bars, 1.0 - 4 * ball],
        rings,
    )
    hue = (0.25 * scene + 0.18 * field + 0.5 * t) % 1.0
    value = np.where(scene == 2, np.clip(1.2 - 2.5 * ball, 0.15, 1.0), 0.55 + 0.45 * field)
    hsv = np.stack(
        [hue * 255, np.full_like(hue, 200.0), np.clip(value, 0, 1) * 255], axis=-1
    ).astype(np.uint8)
    flat = hsv.reshape(num_frames * height, width, 3)
    video = cv2.cvtColor(flat, cv2.COLOR_HSV2RGB_FULL).reshape(num_frames, height, width, 3)
    video.setflags(write=False)
    return video


def read_video(path: str, max_frames: int = MAX_VIDEO_FRAMES) -> np.ndarray | None:
    """Up to ``max_frames`` frames of a video file, ``uint8[N, *VIDEO_SHAPE, 3]`` RGB.

    Raises ``FileNotFoundError``/``PermissionError`` when the file cannot be read;
    returns ``None`` when OpenCV opens no frame of it (no codec for the format).
    """
    label = "distractor 'tv' parameter 'video'"
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{label}: no video file at {path!r}")
    if not os.access(path, os.R_OK):
        raise PermissionError(f"{label}: cannot read the video file {path!r}")
    capture = cv2.VideoCapture(path)
    frames = []
    while capture.isOpened() and len(frames) < max_frames:
        ok, frame = capture.read()
        if not ok:
            break
        frame = cv2.resize(frame, VIDEO_SHAPE[::-1], interpolation=cv2.INTER_AREA)
        frames.append(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))
    capture.release()
    return np.stack(frames) if frames else None


@dataclass(frozen=True, eq=False)
class _Screen:
    rows: slice
    cols: slice
    frames: np.ndarray
    bezel: tuple[tuple[int, int], tuple[int, int]]


class TV(Distractor):
    """A TV on the back wall playing a looping video (the paper: a 4K video at 2x speed).

    The play position advances ``speed`` frames a step and jumps to a random frame with
    probability ``cut_prob``. The video is read whole at construction: a file that OpenCV
    cannot decode falls back to the procedural video with a ``RuntimeWarning``; a file
    that ends loops. Seen by the front camera only.
    """

    name = "tv"
    params = (
        DistractorParam("speed", 2, 1, 16, "video frames advanced per step"),
        DistractorParam("cut_prob", 0.02, 0.0, 1.0, "chance per step of a jump to a random frame"),
        DistractorParam("video", None, doc="video file read with OpenCV; None: built-in video"),
    )
    shift = "moves from left of centre to the right of the wall"
    speed: int
    cut_prob: float
    video: str | None
    CENTRE, SHIFTED_CENTRE = (-0.65, 0.98), (0.8, 0.9)
    """``(x, z)`` of the screen's centre on the back wall."""
    HALF_SIZE = (1.05, 0.58)

    def __init__(self, **values: Any) -> None:
        super().__init__(**values)
        frames = None if self.video is None else read_video(self.video)
        if self.video is not None and frames is None:
            warnings.warn(
                f"OpenCV decoded no frame of the TV video {self.video!r} (is a codec for "
                "its format missing?); playing the built-in procedural video instead",
                RuntimeWarning,
                stacklevel=3,
            )
        self.frames = procedural_video() if frames is None else frames
        self._position = 0

    def reset(self, rng: np.random.Generator) -> None:
        self._position = int(rng.integers(len(self.frames)))

    def step(self, rng: np.random.Generator) -> None:
        if rng.random() < self.cut_prob:
            self._position = int(rng.integers(len(self.frames)))
        else:
            self._position = (self._position + self.speed) % len(self.frames)

    def phase(self) -> np.ndarray:
        return np.array([self._position], dtype=float)

    def layout(self, camera: Camera, shifted: bool) -> _Screen | None:
        if camera.name != "front":
            return None
        x, z = self.SHIFTED_CENTRE if shifted else self.CENTRE
        (half_w, half_h), y = self.HALF_SIZE, WALL_Y
        corners = np.array([[x - half_w, y, z + half_h], [x + half_w, y, z - half_h]])
        (u0, v0), (u1, v1) = np.round(camera.project(corners)[0]).astype(int)
        width, height = u1 - u0, v1 - v0
        frames = np.stack(
            [cv2.resize(f, (width, height), interpolation=cv2.INTER_LINEAR) for f in self.frames]
        )
        # crop what falls outside the image
        top, left = max(0, -v0), max(0, -u0)
        bottom, right = top + camera.size - max(0, v0), left + camera.size - max(0, u0)
        frames = frames[:, top:bottom, left:right]
        rim = max(1, round(0.035 * camera.scale(y)))
        bezel = ((u0 - rim, v0 - rim), (u1 + rim, v1 + rim))
        rows = slice(max(0, v0), max(0, v0) + frames.shape[1])
        cols = slice(max(0, u0), max(0, u0) + frames.shape[2])
        return _Screen(rows, cols, frames, bezel)

    def draw_static(self, canvas: np.ndarray, layout: _Screen) -> None:
        cv2.rectangle(canvas, *layout.bezel, (18, 18, 22), -1)

    def draw(self, canvas: np.ndarray, layout: _Screen) -> None:
        canvas[layout.rows, layout.cols] = layout.frames[self._position]


# ---------------------------------------------------------------- lamp
@dataclass(frozen=True, eq=False)
class _LampLayout:
    shade: tuple[int, int]
    radius: int
    pole: tuple[tuple[int, int], tuple[int, int], int]
    rows: slice
    cols: slice
    glows: np.ndarray
    clip: int


class Lamp(Distractor):
    """A floor lamp behind the bench whose colour drifts round the hue circle.

    The hue takes a Gaussian random-walk step each step; the shade shows the colour and
    throws a soft pool of it on the wall and the bench.
    """

    name = "lamp"
    params = (
        DistractorParam("hue_step", 0.03, 0.0, 0.5, "std of the hue change per step (hue: 0-1)"),
        DistractorParam("glow", 0.6, 0.0, 1.0, "strength of the light thrown on the wall"),
    )
    shift = "moves from the right to the left of the room"
    hue_step: float
    glow: float
    HUES = 32
    """Hue levels the glow is pre-rendered at."""
    POSITION, SHIFTED_POSITION = (1.05, 2.5), (-1.3, 2.45)
    SHADE_HEIGHT, SHADE_RADIUS, GLOW_RADIUS = 0.95, 0.13, 1.0

    def __init__(self, **values: Any) -> None:
        super().__init__(**values)
        self.palette = _hue_palette(self.HUES)
        self._colours = self.palette.tolist()
        self._hue = 0.0

    def reset(self, rng: np.random.Generator) -> None:
        self._hue = float(rng.random())

    def step(self, rng: np.random.Generator) -> None:
        self._hue = (self._hue + self.hue_step * float(rng.standard_normal())) % 1.0

    def phase(self) -> np.ndarray:
        return np.array([self._hue])

    def layout(self, camera: Camera, shifted: bool) -> _LampLayout:
        x, y = self.SHIFTED_POSITION if shifted else self.POSITION
        points = np.array([[x, y, self.SHADE_HEIGHT], [x, y, -0.75]])
        uv, depth = camera.project(points)
        scale = camera.scale(depth[0])
        radius = self.GLOW_RADIUS * scale
        centre = uv[0]
        (c0, r0), (c1, r1) = np.clip(
            np.round([centre - radius, centre + radius]), 0, camera.size
        ).astype(int)
        yy, xx = np.mgrid[r0:r1, c0:c1] + 0.5
        falloff = np.exp(-((yy - centre[1]) ** 2 + (xx - centre[0]) ** 2) / (0.3 * radius**2))
        glows = falloff[None, :, :, None] * self.palette[:, None, None, :] * self.glow
        pole = (_pt(fixed(uv[0])), _pt(fixed(uv[1])), max(1, round(0.025 * scale)))
        return _LampLayout(
            shade=_pt(fixed(centre)),
            radius=max(ONE_PX, round(self.SHADE_RADIUS * scale * ONE_PX)),
            pole=pole,
            rows=slice(r0, r1),
            cols=slice(c0, c1),
            glows=glows.astype(np.uint8),
            clip=camera.occlusion_row,
        )

    def draw_static(self, canvas: np.ndarray, layout: _LampLayout) -> None:
        top, foot, width = layout.pole
        cv2.line(canvas[: layout.clip], top, foot, (40, 40, 44), width, cv2.LINE_AA, SHIFT)

    def draw(self, canvas: np.ndarray, layout: _LampLayout) -> None:
        level = int(self._hue * self.HUES) % self.HUES
        roi = canvas[layout.rows, layout.cols]
        roi[:] = cv2.add(roi, layout.glows[level])
        cv2.circle(
            canvas, layout.shade, layout.radius, self._colours[level], -1, cv2.LINE_AA, SHIFT
        )


# ---------------------------------------------------------------- streamer lights
@dataclass(frozen=True, eq=False)
class _BulbLayout:
    centres: list[tuple[int, int]]
    wire: np.ndarray
    radius_off: int
    width: int
    lit: dict[int, Sprite]
    """The lit look of each bulb in view."""


class StreamerLights(Distractor):
    """A string of coloured bulbs along the top of the back wall, flashing at random.

    Each bulb is a two-state Markov chain that toggles with probability ``switch_prob``
    per step (below 0.5 a bulb tends to stay as it is: the flashing is correlated).
    """

    name = "streamers"
    params = (
        DistractorParam("num_bulbs", 14, 2, 40, "number of bulbs on the string"),
        DistractorParam("switch_prob", 0.25, 0.0, 1.0, "chance per step that a bulb toggles"),
    )
    shift = "removed"
    num_bulbs: int
    switch_prob: float
    SPAN, HEIGHT, SAG = 1.9, 2.1, 0.22

    def __init__(self, **values: Any) -> None:
        super().__init__(**values)
        colours = _hue_palette(self.num_bulbs).astype(int)
        self.colours, self.dim = colours.tolist(), (colours // 4 + 30).tolist()
        self._on = np.zeros(self.num_bulbs, dtype=bool)

    def reset(self, rng: np.random.Generator) -> None:
        self._on = rng.random(self.num_bulbs) < 0.5

    def step(self, rng: np.random.Generator) -> None:
        self._on ^= rng.random(self.num_bulbs) < self.switch_prob

    def phase(self) -> np.ndarray:
        return self._on.astype(float)

    def _curve(self, x: np.ndarray, lift: float = 0.0) -> np.ndarray:
        z = self.HEIGHT + lift - self.SAG * (1 - (x / self.SPAN) ** 2)
        return np.column_stack([x, np.full_like(x, WALL_Y - 0.03), z])

    def layout(self, camera: Camera, shifted: bool) -> _BulbLayout | None:
        if shifted:
            return None
        uv, depth = camera.project(self._curve(np.linspace(-self.SPAN, self.SPAN, self.num_bulbs)))
        scale = camera.scale(float(depth.mean()))
        centres = [_pt(p) for p in fixed(uv)]
        radius_on = max(ONE_PX, round(0.09 * scale * ONE_PX))
        backdrop = np.full((camera.size, camera.size, 3), WALL_RGB, dtype=np.uint8)
        lit = {}
        for i, (centre, colour) in enumerate(zip(centres, self.colours, strict=True)):
            drawn = backdrop.copy()
            cv2.circle(drawn, centre, radius_on, colour, -1, cv2.LINE_AA, SHIFT)
            sprite = Sprite.from_drawing(drawn, backdrop)
            if sprite is not None:
                lit[i] = sprite
        if not lit:
            return None
        wire = self._curve(np.linspace(-self.SPAN - 0.3, self.SPAN + 0.3, 48), lift=0.04)
        return _BulbLayout(
            centres=centres,
            wire=fixed(camera.project(wire)[0]),
            radius_off=max(ONE_PX, round(0.035 * scale * ONE_PX)),
            width=max(1, round(0.012 * scale)),
            lit=lit,
        )

    def draw_static(self, canvas: np.ndarray, layout: _BulbLayout) -> None:
        cv2.polylines(canvas, [layout.wire], False, (50, 60, 50), layout.width, cv2.LINE_AA, SHIFT)
        for centre, dim in zip(layout.centres, self.dim, strict=True):
            cv2.circle(canvas, centre, layout.radius_off, dim, -1, cv2.LINE_AA, SHIFT)

    def draw(self, canvas: np.ndarray, layout: _BulbLayout) -> None:
        for i in np.flatnonzero(self._on).tolist():
            sprite = layout.lit.get(i)
            if sprite is not None:
                sprite.paste(canvas)


# ---------------------------------------------------------------- drinking birds
@dataclass(frozen=True, eq=False)
class _BirdLayout:
    birds: list[int]
    poses: list[list[Sprite | None]]
    legs: list[tuple[tuple[int, int], tuple[int, int], tuple[int, int]]]
    glasses: list[tuple[int, int]]
    width: int
    glass_radius: int


class DrinkingBirds(Distractor):
    """Drinking-bird toys on the bench beside the grid, each bobbing like a pendulum.

    Bird ``i`` tips from upright towards its glass and back once per cycle; its cycle
    phase advances ``1 / period`` a step, each step's advance jittered by ``noise``
    (relative std), so the birds drift out of step with one another.
    """

    name = "birds"
    params = (
        DistractorParam("count", 4, 1, 4, "number of birds"),
        DistractorParam("period", 12.0, 2.0, 200.0, "mean steps per bob"),
        DistractorParam("noise", 0.15, 0.0, 1.0, "relative std of each step's phase advance"),
    )
    shift = "the two at the back are removed, the two in front move nearer the front edge"
    count: int
    period: float
    noise: float
    PLACES = ((-0.62, 1.95), (0.62, 1.95), (-0.7, 1.4), (0.7, 1.4))
    SHIFTED_PLACES = (None, None, (-0.55, 1.12), (0.55, 1.12))
    PIVOT, HEAD, TAIL, TIP = 0.2, 0.13, 0.09, 1.25
    """Pivot height, pivot-to-head and pivot-to-tail lengths (m), largest tip (rad)."""
    POSES = 32
    """Tip angles each bird is pre-drawn at."""

    def __init__(self, **values: Any) -> None:
        super().__init__(**values)
        self._phase = np.zeros(self.count)

    def reset(self, rng: np.random.Generator) -> None:
        self._phase = rng.random(self.count)

    def step(self, rng: np.random.Generator) -> None:
        jitter = 1.0 + self.noise * rng.standard_normal(self.count)
        self._phase = (self._phase + jitter / self.period) % 1.0

    def phase(self) -> np.ndarray:
        return self._phase.copy()

    def layout(self, camera: Camera, shifted: bool) -> _BirdLayout | None:
        places = (self.SHIFTED_PLACES if shifted else self.PLACES)[: self.count]
        birds = [i for i, place in enumerate(places) if place is not None]
        if not birds:
            return None
        tip = self.TIP * 0.5 * (1 - np.cos(2 * np.pi * np.arange(self.POSES) / self.POSES))
        backdrop = np.full((camera.size, camera.size, 3), BENCH_RGB, dtype=np.uint8)
        poses, legs, glasses = [], [], []
        for i in birds:
            x, y = places[i]
            side = -1.0 if x < 0 else 1.0  # the glass stands on the outer side
            pivot = np.array([x, y, self.PIVOT])
            scale = camera.scale(float(camera.project(pivot)[1]))
            width = max(1, round(0.025 * scale))
            lean = np.column_stack([side * np.sin(tip), np.zeros_like(tip), np.cos(tip)])
            heads = fixed(camera.project(pivot + self.HEAD * lean)[0]).tolist()
            tails = fixed(camera.project(pivot - self.TAIL * lean)[0]).tolist()
            head_radius = max(ONE_PX, round(0.04 * scale * ONE_PX))
            tail_radius = max(ONE_PX, round(0.045 * scale * ONE_PX))
            sprites = []
            for head, tail in zip(heads, tails, strict=True):
                drawn = backdrop.copy()
                cv2.line(drawn, tail, head, (120, 200, 235), width, cv2.LINE_AA, SHIFT)
                cv2.circle(drawn, tail, tail_radius, (60, 120, 230), -1, cv2.LINE_AA, SHIFT)
                cv2.circle(drawn, head, head_radius, (230, 30, 60), -1, cv2.LINE_AA, SHIFT)
                sprites.append(Sprite.from_drawing(drawn, backdrop))
            poses.append(sprites)
            stand = np.array(
                [[x - 0.05, y, 0.0], [x + 0.05, y, 0.0], pivot, [x + side * 0.17, y, 0.05]]
            )
            left, right, top, glass = (_pt(p) for p in fixed(camera.project(stand)[0]))
            legs.append((left, right, top))
            glasses.append(glass)
        _, depth = camera.project(np.array([(*places[i], self.PIVOT) for i in birds]))
        scale = camera.scale(float(depth.mean()))
        return _BirdLayout(
            birds=birds,
            poses=poses,
            legs=legs,
            glasses=glasses,
            width=max(1, round(0.025 * scale)),
            glass_radius=max(ONE_PX, round(0.045 * scale * ONE_PX)),
        )

    def draw_static(self, canvas: np.ndarray, layout: _BirdLayout) -> None:
        for left, right, top in layout.legs:
            cv2.line(canvas, left, top, (70, 90, 160), layout.width, cv2.LINE_AA, SHIFT)
            cv2.line(canvas, right, top, (70, 90, 160), layout.width, cv2.LINE_AA, SHIFT)
        for glass in layout.glasses:
            cv2.circle(canvas, glass, layout.glass_radius, (150, 200, 230), -1, cv2.LINE_AA, SHIFT)

    def draw(self, canvas: np.ndarray, layout: _BirdLayout) -> None:
        poses = ((self._phase * self.POSES).astype(int) % self.POSES).tolist()
        for sprites, bird in zip(layout.poses, layout.birds, strict=True):
            sprite = sprites[poses[bird]]
            if sprite is not None:
                sprite.paste(canvas)


# ---------------------------------------------------------------- people
SHIRTS = np.array(
    [
        (40, 90, 200),
        (30, 150, 70),
        (200, 40, 120),
        (240, 240, 240),
        (30, 30, 36),
        (120, 60, 160),
        (20, 160, 170),
        (230, 200, 40),
        (150, 30, 30),
        (90, 110, 130),
    ],
    dtype=np.uint8,
)
"""Shirt colours of the walkers (no orange: that is the arm's colour)."""
SKINS = np.array([(240, 200, 170), (200, 150, 110), (140, 95, 60), (90, 60, 40)], dtype=np.uint8)
SHIRT_RGB, SKIN_RGB = SHIRTS.tolist(), SKINS.tolist()


@dataclass(frozen=True, eq=False)
class _PeopleLayout:
    u0: list[list[float]]
    """Pixel column of each walker's joints at ``x = 0``..."""
    du: list[list[float]]
    """...and its change per metre of ``x`` (the view distance does not depend on x)."""
    v: list[list[int]]
    order: list[int]
    arm: list[int]
    torso: list[int]
    head: list[int]
    clip: int


class WalkingPeople(Distractor):
    """People walking left and right behind the bench, in front of the wall and the TV.

    Each walker keeps a lane at its own depth and a steady speed; past the edge of the
    room it leaves, and a new walker (new colours, speed and direction) comes in at an
    edge. Arms swing with the gait. The bench hides everything below its back edge.
    """

    name = "people"
    params = (
        DistractorParam("count", 2, 1, 4, "number of walkers"),
        DistractorParam("speed", 0.07, 0.0, 0.5, "mean walking speed, metres per step"),
    )
    shift = "walk closer to the bench"
    count: int
    speed: float
    LANES = (2.35, 2.5, 2.42, 2.58)
    SHIFT_TOWARDS_BENCH = 0.12
    EDGE = 2.2
    """Walkers leave beyond ``|x| = EDGE`` metres."""
    JOINT_HEIGHTS = (0.2, 0.68, 0.86, 0.62, 0.2, 0.2)
    """Hip, neck, head, shoulder and two hands, in metres above the bench top."""
    SWING = 0.3
    """Hand swing along the walking direction, metres."""

    def __init__(self, **values: Any) -> None:
        super().__init__(**values)
        self._x = np.zeros(self.count)
        self._velocity = np.zeros(self.count)
        self._gait = np.zeros(self.count)
        self._looks = np.zeros((self.count, 2), dtype=np.int64)

    def reset(self, rng: np.random.Generator) -> None:
        self._x = rng.uniform(-self.EDGE, self.EDGE, self.count)
        self._gait = rng.random(self.count)
        for i in range(self.count):
            self._new_walker(i, rng)

    def _new_walker(self, i: int, rng: np.random.Generator) -> None:
        direction = 1.0 if rng.random() < 0.5 else -1.0
        self._velocity[i] = direction * self.speed * rng.uniform(0.7, 1.3)
        self._looks[i] = rng.integers(len(SHIRTS)), rng.integers(len(SKINS))

    def step(self, rng: np.random.Generator) -> None:
        self._x += self._velocity
        self._gait = (self._gait + np.abs(self._velocity) / 0.6) % 1.0
        for i in np.flatnonzero(np.abs(self._x) > self.EDGE):
            self._new_walker(i, rng)
            self._x[i] = -np.sign(self._velocity[i]) * self.EDGE

    def phase(self) -> np.ndarray:
        return np.concatenate([self._x, self._gait, self._looks[:, 0].astype(float)])

    def layout(self, camera: Camera, shifted: bool) -> _PeopleLayout:
        if abs(camera.axes[2, 0]) > 1e-9:
            raise ValueError("walkers are drawn for cameras that look across the x axis")
        lanes = np.array(self.LANES[: self.count]) - (self.SHIFT_TOWARDS_BENCH if shifted else 0)
        heights = np.array(self.JOINT_HEIGHTS)
        points = np.zeros((self.count, len(heights), 3))
        points[:, :, 1] = lanes[:, None]
        points[:, :, 2] = heights
        uv, depth = camera.project(points)
        scale = np.asarray(camera.scale(depth[:, 0]))
        du = np.asarray(camera.scale(depth))

        def width(metres: float) -> list[int]:
            return [max(1, round(metres * k)) for k in scale]

        return _PeopleLayout(
            u0=uv[..., 0].tolist(),
            du=du.tolist(),
            v=fixed(uv[..., 1]).tolist(),
            order=np.argsort(depth[:, 0])[::-1].tolist(),
            arm=width(0.09),
            torso=width(0.34),
            head=[max(ONE_PX, round(0.12 * k * ONE_PX)) for k in scale],
            clip=camera.occlusion_row,
        )

    def draw(self, canvas: np.ndarray, layout: _PeopleLayout) -> None:
        view = canvas[: layout.clip]
        xs, gaits, looks = self._x.tolist(), self._gait.tolist(), self._looks.tolist()
        for i in layout.order:
            x, swing = xs[i], self.SWING * math.sin(2 * math.pi * gaits[i])
            along = (x, x, x, x, x + swing, x - swing)  # the hands swing in opposition
            hip, neck, head, shoulder, hand_a, hand_b = (
                (int(ONE_PX * (u + du * a) + 0.5), v)
                for u, du, a, v in zip(layout.u0[i], layout.du[i], along, layout.v[i], strict=True)
            )
            shirt, skin = SHIRT_RGB[looks[i][0]], SKIN_RGB[looks[i][1]]
            cv2.line(view, shoulder, hand_b, shirt, layout.arm[i], cv2.LINE_AA, SHIFT)
            cv2.line(view, hip, neck, shirt, layout.torso[i], cv2.LINE_AA, SHIFT)
            cv2.circle(view, head, layout.head[i], skin, -1, cv2.LINE_AA, SHIFT)
            cv2.line(view, shoulder, hand_a, skin, layout.arm[i], cv2.LINE_AA, SHIFT)


# ---------------------------------------------------------------- camera effects
class Lighting(Distractor):
    """Room lighting: brightness and a warm/cool colour cast drift as AR(1) processes.

    Both follow ``v' = correlation * v + sqrt(1 - correlation^2) * std * noise``, so
    their stationary spread is ``amplitude`` and ``tint``. Applies to the whole frame.
    """

    name = "lighting"
    params = (
        DistractorParam("amplitude", 0.2, 0.0, 0.5, "std of the brightness around 1"),
        DistractorParam("tint", 0.06, 0.0, 0.3, "std of the warm (+) / cool (-) colour cast"),
        DistractorParam("correlation", 0.97, 0.0, 0.999, "AR(1) coefficient per step"),
    )
    shift = "unchanged"
    camera_effect = True
    amplitude: float
    tint: float
    correlation: float

    def __init__(self, **values: Any) -> None:
        super().__init__(**values)
        self._state = np.zeros(2)

    def _spread(self) -> np.ndarray:
        return np.array([self.amplitude, self.tint])

    def reset(self, rng: np.random.Generator) -> None:
        self._state = self._spread() * rng.standard_normal(2)

    def step(self, rng: np.random.Generator) -> None:
        innovation = np.sqrt(1 - self.correlation**2) * self._spread() * rng.standard_normal(2)
        self._state = self.correlation * self._state + innovation

    def phase(self) -> np.ndarray:
        return self._state.copy()

    def draw(self, canvas: np.ndarray, layout: Camera) -> None:
        level = max(0.3, 1.0 + float(self._state[0]))
        warm = float(self._state[1])
        gains = np.zeros((3, 3), dtype=np.float32)
        gains.flat[::4] = level * (1 + warm), level, level * (1 - warm)
        cv2.transform(canvas, gains, dst=canvas)


class CameraJitter(Distractor):
    """Small camera shake: the image shifts by an AR(1) offset of a few pixels.

    The offset is ``amplitude`` (std) times the image side, rounded to whole pixels;
    the uncovered border repeats the edge pixels.
    """

    name = "jitter"
    params = (
        DistractorParam("amplitude", 0.01, 0.0, 0.05, "std of the shift, fraction of image side"),
        DistractorParam("correlation", 0.8, 0.0, 0.999, "AR(1) coefficient per step"),
    )
    shift = "unchanged"
    camera_effect = True
    amplitude: float
    correlation: float

    def __init__(self, **values: Any) -> None:
        super().__init__(**values)
        self._offset = np.zeros(2)

    def reset(self, rng: np.random.Generator) -> None:
        self._offset = self.amplitude * rng.standard_normal(2)

    def step(self, rng: np.random.Generator) -> None:
        innovation = np.sqrt(1 - self.correlation**2) * self.amplitude * rng.standard_normal(2)
        self._offset = self.correlation * self._offset + innovation

    def phase(self) -> np.ndarray:
        return self._offset.copy()

    def draw(self, canvas: np.ndarray, layout: Camera) -> None:
        limit = layout.size // 8
        dx, dy = (min(limit, max(-limit, round(v * layout.size))) for v in self._offset.tolist())
        if dy > 0:
            canvas[dy:] = canvas[:-dy]
            canvas[:dy] = canvas[dy]
        elif dy < 0:
            canvas[:dy] = canvas[-dy:]
            canvas[dy:] = canvas[dy - 1]
        if dx > 0:
            canvas[:, dx:] = canvas[:, :-dx]
            canvas[:, :dx] = canvas[:, dx : dx + 1]
        elif dx < 0:
            canvas[:, :dx] = canvas[:, -dx:]
            canvas[:, dx:] = canvas[:, dx - 1 : dx]


# ---------------------------------------------------------------- registry
DISTRACTORS: dict[str, type[Distractor]] = {
    cls.name: cls
    for cls in (TV, Lamp, StreamerLights, DrinkingBirds, WalkingPeople, Lighting, CameraJitter)
}
"""Every distractor by name, in drawing order."""

DistractorSpec = Sequence[str] | Mapping[str, Mapping[str, Any]]


def make_distractors(spec: DistractorSpec) -> list[Distractor]:
    """The distractors that ``spec`` switches on, in drawing order.

    Args:
        spec: names to switch on with their default parameters (``[]``: none), or a
            mapping from name to a mapping of parameter overrides.
    """
    if isinstance(spec, str):
        raise TypeError(
            f"distractors must be a list of names or a dict of name -> parameters, got the "
            f"string {spec!r}; write [{spec!r}]"
        )
    settings = dict(spec) if isinstance(spec, Mapping) else {name: {} for name in spec}
    unknown = sorted(str(name) for name in settings if name not in DISTRACTORS)
    if unknown:
        raise ValueError(f"unknown distractor(s) {unknown}; choose from {list(DISTRACTORS)}")
    made = []
    for name, cls in DISTRACTORS.items():
        if name in settings:
            values = settings[name]
            if not isinstance(values, Mapping):
                raise TypeError(
                    f"distractors[{name!r}] must be a dict of parameters, got {values!r}"
                )
            made.append(cls(**values))
    return made
