"""Pixels from any env: ``uint8[H, W, 3]`` frames at a chosen size, with a frame cache.

The frame comes from the env's image observation, from the image entry of a ``Dict``
observation (MiniGrid's ``RGBImgObsWrapper``), or from ``render()`` with
``render_mode="rgb_array"``; it is resized with OpenCV (``INTER_AREA``). Stock renderers
can be slow (Gymnasium's toy-text envs draw through pygame), so when the frame is a
function of the ground-truth state, a cache keyed by ``info["endo_state"]`` (or
``info["frame_state"]``, where the env reports the state its frame is drawn from; bounded in
bytes, least recently used first out) replaces the render by a dictionary look-up. A
key's first look-up draws the frame once more and refuses one that differs: a frame that
shows more than its key (the last move, an animation) is caught there instead of being
replayed stale for good. It is a check, not a proof: a key whose frames differ only on
later visits passes.

Example:
    >>> import gymnasium as gym
    >>> env = Pixels(gym.make("CartPole-v1", render_mode="rgb_array"), size=48)
    >>> obs, _ = env.reset(seed=0)
    >>> obs.shape, obs.dtype
    ((48, 48, 3), dtype('uint8'))
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, SupportsFloat

import cv2
import gymnasium as gym
import numpy as np

from exo_envs.validation import check_choice, check_frame_bytes, check_int

SOURCES = ("auto", "observation", "dict", "render")
"""Where the frame comes from; ``auto`` picks the first that the env has."""


def frame_size(size: int | tuple[int, int] | list[int], name: str = "size") -> tuple[int, int]:
    """``(height, width)`` from an int (square) or a pair, each >= 1, of RGB frames within
    :data:`~exo_envs.validation.MAX_FRAME_BYTES`.

    Example:
        >>> frame_size(48), frame_size([32, 64])
        ((48, 48), (32, 64))
    """
    if isinstance(size, (tuple, list)):
        if len(size) != 2:
            raise ValueError(f"{name} must be an int or a (height, width) pair, got {size!r}")
        shape = check_int(size[0], f"{name}[0]", low=1), check_int(size[1], f"{name}[1]", low=1)
    else:
        shape = (check_int(size, name, low=1),) * 2
    check_frame_bytes((*shape, 3), f"{name}={size!r}", f"use a smaller {name}")
    return shape


def to_rgb(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``image`` (HxW, HxWx3 or HxWx4, any numeric dtype) as ``uint8[size[0], size[1], 3]``."""
    image = np.asarray(image)
    if image.ndim == 2:
        image = np.repeat(image[..., None], 3, axis=2)
    if image.ndim != 3 or image.shape[2] not in (1, 3, 4):
        raise ValueError(f"a frame must be HxW, HxWx3 or HxWx4, got shape {image.shape}")
    if image.shape[2] == 1:
        image = np.repeat(image, 3, axis=2)
    image = image[..., :3]
    if image.dtype != np.uint8:
        image = np.clip(image, 0, 255).astype(np.uint8)
    if image.shape[:2] != size:
        image = cv2.resize(image, (size[1], size[0]), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(image)


@dataclass(frozen=True)
class PixelsConfig:
    """Settings of :class:`Pixels`.

    Attributes:
        size: frame height and width (an int for a square frame).
        source: ``auto``, ``observation`` (an image observation), ``dict`` (the
            ``image_key`` entry of a ``Dict`` observation) or ``render`` (``rgb_array``).
        image_key: the image entry of a ``Dict`` observation.
        cache_bytes: bound of the frame cache in bytes; 0 turns it off. Use it only when
            the frame is a function of ``info["endo_state"]`` (or of ``info["frame_state"]``,
            where the env reports one); a key whose frame changes raises ValueError.
    """

    size: int | tuple[int, int] = 48
    source: str = "auto"
    image_key: str = "image"
    cache_bytes: int = 0

    def __post_init__(self) -> None:
        frame_size(self.size)
        check_choice(self.source, "source", SOURCES)
        check_int(self.cache_bytes, "cache_bytes", low=0)


def _pick_source(env: gym.Env, config: PixelsConfig) -> str:
    space = env.observation_space
    image_obs = isinstance(space, gym.spaces.Box) and len(space.shape) == 3
    image_dict = (
        isinstance(space, gym.spaces.Dict)
        and config.image_key in space.spaces
        and len(space[config.image_key].shape) in (2, 3)
    )
    renders = env.render_mode == "rgb_array"
    available = {"observation": image_obs, "dict": image_dict, "render": renders}
    if config.source != "auto":
        if not available[config.source]:
            raise TypeError(_no_frame_message(env, f"source={config.source!r} is not available"))
        return config.source
    for source, ok in available.items():
        if ok:
            return source
    raise TypeError(_no_frame_message(env, "it has no frame"))


def _no_frame_message(env: gym.Env, what: str) -> str:
    return (
        f"Pixels cannot get a frame from {env} ({what}): its observation space is "
        f"{env.observation_space} and its render_mode is {env.render_mode!r}. Make it with "
        "gym.make(id, render_mode='rgb_array'), or give it an image observation (HxWx3 Box, "
        "or a Dict with an 'image' entry: pass image_key= for another name)"
    )


class Pixels(gym.Wrapper[np.ndarray, Any, Any, Any], gym.utils.RecordConstructorArgs):
    """Observations become ``uint8[H, W, 3]`` frames of the env, resized with OpenCV.

    Args:
        env: any env with an image observation, a ``Dict`` with an image, or
            ``render_mode="rgb_array"``.
        size: frame height and width (an int for a square frame).
        source: see :class:`PixelsConfig`.
        image_key: see :class:`PixelsConfig`.
        cache_bytes: bound of the frame cache (0: off); keyed by ``info["frame_state"]``
            where the env reports one (the state its frame is drawn from, where that holds
            exogenous parts too: Taxi's destination), else ``info["endo_state"]``.

    Raises:
        TypeError: the env has no frame to give.
        ValueError: a size <= 0 or an unknown source; from ``reset`` or ``step``, a
            cached key whose frame is drawn differently on another visit.
    """

    def __init__(
        self,
        env: gym.Env,
        size: int | tuple[int, int] = 48,
        source: str = "auto",
        image_key: str = "image",
        cache_bytes: int = 0,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self, size=size, source=source, image_key=image_key, cache_bytes=cache_bytes
        )
        super().__init__(env)
        self.config = PixelsConfig(size, source, image_key, cache_bytes)
        self.size = frame_size(size)
        self.source = _pick_source(env, self.config)
        self.observation_space = gym.spaces.Box(0, 255, (*self.size, 3), np.uint8)
        # each key's frame, and whether a redraw has confirmed it (see _check_redrawn)
        self._cache: OrderedDict[Any, tuple[np.ndarray, bool]] = OrderedDict()
        self._frame_bytes = self.size[0] * self.size[1] * 3
        self.cache_hits = 0
        self.cache_misses = 0

    @property
    def max_cached(self) -> int:
        """How many frames the cache holds at most."""
        return self.config.cache_bytes // self._frame_bytes

    def share_cache(self, other: Pixels) -> None:
        """Use ``other``'s frame cache (for copies of one env whose frames are the same)."""
        if other.size != self.size:
            raise ValueError(f"cannot share a cache of {other.size} frames with {self.size}")
        self._cache = other._cache

    def frame(self, obs: Any, info: dict[str, Any]) -> np.ndarray:
        """The frame of the current state: from the cache, or drawn (and cached)."""
        if self.max_cached == 0:
            return self._draw(obs)
        if "endo_state" not in info:
            raise KeyError(
                "the Pixels frame cache is keyed by info['endo_state'], which the env does not "
                "report: wrap it with exo_envs.stock.GroundTruth(env, state_fn) first, or pass "
                "cache_bytes=0"
            )
        key = info.get("frame_state", info["endo_state"])
        cached = self._cache.get(key)
        if cached is not None:
            self._cache.move_to_end(key)
            self.cache_hits += 1
            frame, checked = cached
            if not checked:
                self._check_redrawn(key, frame, obs, "frame_state" in info)
            return frame
        self.cache_misses += 1
        frame = self._draw(obs)
        frame.flags.writeable = False  # shared by every look-up: nobody may paint on it
        self._cache[key] = (frame, False)
        if len(self._cache) > self.max_cached:
            self._cache.popitem(last=False)
        return frame

    def _check_redrawn(self, key: Any, frame: np.ndarray, obs: Any, framed: bool) -> None:
        """On a key's first cache hit, draw its frame again and compare: a frame that
        shows more than its key (the last move, an animation, an exogenous part) would
        otherwise be replaced by a stale one without a word. One extra draw per key."""
        if not np.array_equal(self._draw(obs), frame):
            name = "info['frame_state']" if framed else "info['endo_state']"
            raise ValueError(
                f"the Pixels frame cache found two different frames for {name} = {key!r}: "
                "the frame shows more than that state (the last move, an animation, an "
                "exogenous part). Report the state the frame is drawn from as "
                "info['frame_state'] (exo_envs.stock.GroundTruth.frame_state), or pass "
                "cache_bytes=0"
            )
        self._cache[key] = (frame, True)

    def _draw(self, obs: Any) -> np.ndarray:
        if self.source == "observation":
            image = obs
        elif self.source == "dict":
            image = obs[self.config.image_key]
        else:
            image = self.env.render()
            if image is None:
                raise TypeError(_no_frame_message(self.env, "render() returned None"))
        return to_rgb(image, self.size)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        return self.frame(obs, info), info

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self.frame(obs, info), reward, terminated, truncated, info

    def render(self) -> Any:
        return self.env.render()
