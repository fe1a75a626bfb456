"""Background: a looping video behind the scene, keyed out of the env's background colour.

The video is your own file (read once with ``cv2.VideoCapture``, resized to the frame,
at most ``max_frames`` frames) or procedural (moving colour waves, redrawn at each seeded
reset, looping seamlessly every ``loop_frames`` steps). Where the env has a plain
background colour (given as ``key_colour``, or found at the first reset: the most common
colour if it covers at least ``min_key_fraction`` of the frame), the video replaces the
pixels within ``tolerance`` of it; otherwise it is blended over the whole frame with
``opacity`` (a plain moving texture). The loop starts at a random frame of the stream;
``info["exo_state"]`` gets the loop index.

Example:
    >>> import gymnasium as gym
    >>> from exo_envs.noise.pixels import Pixels
    >>> env = Background(Pixels(gym.make("CartPole-v1", render_mode="rgb_array")))
    >>> obs, info = env.reset(seed=0)
    >>> env.key_colour  # CartPole's white background is keyed out
    (255, 255, 255)
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, ClassVar

import cv2
import gymnasium as gym
import numpy as np

from exo_envs.noise.stream import NoiseWrapper
from exo_envs.validation import check_float, check_int


@dataclass(frozen=True)
class BackgroundConfig:
    """Settings of :class:`Background`.

    Attributes:
        video: path of a video file OpenCV can read; ``None``: procedural waves.
        key_colour: the env's background colour ``[r, g, b]``; ``None``: find it at the
            first reset.
        tolerance: largest per-channel difference to the key colour that is keyed out.
        min_key_fraction: a found colour must cover this share of the frame to be keyed.
        opacity: blend weight of the video where nothing can be keyed out, in (0, 1].
        loop_frames: length of the procedural loop, or most frames read from the file.
    """

    video: str | None = None
    key_colour: tuple[int, int, int] | None = None
    tolerance: int = 0
    min_key_fraction: float = 0.2
    opacity: float = 0.35
    loop_frames: int = 64

    def __post_init__(self) -> None:
        if self.video is not None and not isinstance(self.video, (str, os.PathLike)):
            raise TypeError(f"video must be a path or None, got {self.video!r}")
        if self.key_colour is not None:
            if len(self.key_colour) != 3:
                raise ValueError(f"key_colour must be [r, g, b], got {self.key_colour!r}")
            for value in self.key_colour:
                check_int(value, "key_colour entries", low=0, high=255)
        check_int(self.tolerance, "tolerance", low=0, high=255)
        check_float(self.min_key_fraction, "min_key_fraction", low=0.0, high=1.0)
        check_float(self.opacity, "opacity", low=1e-6, high=1.0)
        check_int(self.loop_frames, "loop_frames", low=1)


def read_video(path: str | os.PathLike, size: tuple[int, int], max_frames: int) -> np.ndarray:
    """``uint8[T, H, W, 3]`` RGB frames of a video file, resized, at most ``max_frames``.

    Raises:
        FileNotFoundError: no such file.
        ValueError: OpenCV cannot open or decode it.
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(
            f"background video {path!r} does not exist: pass the path of a video file, or "
            "video=None for the procedural background"
        )
    capture = cv2.VideoCapture(path)
    frames = []
    try:
        if not capture.isOpened():
            raise ValueError(
                f"OpenCV cannot open the background video {path!r}: convert it to a format "
                "your OpenCV build decodes (e.g. MJPG .avi or H.264 .mp4), or pass video=None"
            )
        while len(frames) < max_frames:
            ok, bgr = capture.read()
            if not ok:
                break
            rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            frames.append(cv2.resize(rgb, (size[1], size[0]), interpolation=cv2.INTER_AREA))
    finally:
        capture.release()
    if not frames:
        raise ValueError(
            f"the background video {path!r} opened but has no frame OpenCV can decode: "
            "re-encode it (e.g. MJPG .avi), or pass video=None"
        )
    return np.stack(frames)


def procedural_video(rng: np.random.Generator, size: tuple[int, int], frames: int) -> np.ndarray:
    """``uint8[frames, H, W, 3]``: three coloured plane waves drifting across the frame.

    Each wave moves a whole number of periods per loop, so the loop is seamless.

    Example:
        >>> video = procedural_video(np.random.default_rng(0), (8, 8), 4)
        >>> video.shape, video.dtype
        ((4, 8, 8, 3), dtype('uint8'))
    """
    height, width = size
    rows, cols = np.meshgrid(
        np.arange(height, dtype=np.float32), np.arange(width, dtype=np.float32), indexing="ij"
    )
    time = np.arange(frames, dtype=np.float32)[:, None, None] / frames
    video = np.zeros((frames, height, width, 3), dtype=np.float32)
    for _ in range(3):
        angle = rng.uniform(0.0, 2.0 * np.pi)
        wavelength = rng.uniform(0.3, 1.0) * max(height, width)
        laps = int(rng.integers(1, 3)) * (1 if rng.random() < 0.5 else -1)
        phase = (np.cos(angle) * rows + np.sin(angle) * cols) * (2.0 * np.pi / wavelength)
        wave = 0.5 + 0.5 * np.sin(phase[None] + 2.0 * np.pi * laps * time)
        colour = rng.uniform(40.0, 200.0, size=3).astype(np.float32)
        video += wave[..., None] * colour / 3.0
    return np.clip(video * 1.6, 0, 255).astype(np.uint8)


def modal_colour(frame: np.ndarray) -> tuple[tuple[int, int, int], float]:
    """The most common colour of ``frame`` and the share of pixels that have it."""
    packed = (frame[..., 0].astype(np.int64) << 16) | (frame[..., 1].astype(np.int64) << 8)
    packed |= frame[..., 2]
    values, counts = np.unique(packed.ravel(), return_counts=True)
    best = int(values[counts.argmax()])
    colour = ((best >> 16) & 255, (best >> 8) & 255, best & 255)
    return colour, float(counts.max() / packed.size)


class Background(NoiseWrapper):
    """A looping video keyed in behind the scene (or blended over it).

    Args:
        env: an env with ``uint8[H, W, 3]`` observations.
        video, key_colour, tolerance, min_key_fraction, opacity, loop_frames: see
            :class:`BackgroundConfig`.
        stream: see :class:`~exo_envs.noise.stream.NoiseWrapper`.

    Raises:
        FileNotFoundError: ``video`` does not exist.
        ValueError: OpenCV cannot read ``video``.
    """

    kind: ClassVar[str] = "background"

    def __init__(
        self,
        env: gym.Env,
        video: str | None = None,
        key_colour: tuple[int, int, int] | list[int] | None = None,
        tolerance: int = 0,
        min_key_fraction: float = 0.2,
        opacity: float = 0.35,
        loop_frames: int = 64,
        stream: int = 0,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self,
            video=video,
            key_colour=key_colour,
            tolerance=tolerance,
            min_key_fraction=min_key_fraction,
            opacity=opacity,
            loop_frames=loop_frames,
            stream=stream,
        )
        super().__init__(env, stream)
        colour = None if key_colour is None else tuple(key_colour)
        self.config = BackgroundConfig(
            video, colour, tolerance, min_key_fraction, opacity, loop_frames
        )
        self._file_video = (
            None if video is None else read_video(video, self.frame_shape, loop_frames)
        )
        self.key_colour: tuple[int, int, int] | None = colour
        self._key_checked = colour is not None
        self._video = self._file_video
        self._index = 0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if not self._key_checked:  # the env's own first frame, before any noise
            frame, _ = self.env.reset(seed=seed, options=options)
            found, share = modal_colour(np.asarray(frame))
            self.key_colour = found if share >= self.config.min_key_fraction else None
            self._key_checked = True
        return super().reset(seed=seed, options=options)

    def _start(self, rng: np.random.Generator) -> None:
        if self._file_video is None:
            self._video = procedural_video(rng, self.frame_shape, self.config.loop_frames)
        assert self._video is not None
        self._index = int(rng.integers(len(self._video)))

    def _advance(self, rng: np.random.Generator) -> None:
        assert self._video is not None
        self._index = (self._index + 1) % len(self._video)

    def draw(self, frame: np.ndarray) -> np.ndarray:
        assert self._video is not None
        back = self._video[self._index]
        if self.key_colour is None:
            alpha = self.config.opacity
            return ((1.0 - alpha) * frame + alpha * back).astype(np.uint8)
        diff = np.abs(frame.astype(np.int16) - np.array(self.key_colour, dtype=np.int16))
        keyed = (diff <= self.config.tolerance).all(axis=2)
        out = frame.copy()
        out[keyed] = back[keyed]
        return out

    def exo_state(self) -> np.ndarray:
        return np.array([float(self._index)])
