"""Overlay: coloured blocks or discs that drift over the frame, occluding the agent at times.

Each sprite moves with a velocity that takes a small random kick every step and bounces
off the frame's edges (a temporally correlated exogenous process); its colour is drawn at
the seeded reset. ``info["exo_state"]`` gets the sprites' top-left corners (row, column).

Example:
    >>> import gymnasium as gym
    >>> from exo_envs.noise.pixels import Pixels
    >>> env = Overlay(Pixels(gym.make("CartPole-v1", render_mode="rgb_array")), num_sprites=2)
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, info["exo_state"].shape
    ((48, 48, 3), (4,))
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import gymnasium as gym
import numpy as np

from exo_envs.noise.stream import NoiseWrapper
from exo_envs.validation import check_choice, check_float, check_int

SHAPES = ("block", "disc")


@dataclass(frozen=True)
class OverlayConfig:
    """Settings of :class:`Overlay`.

    Attributes:
        num_sprites: how many sprites (>= 1).
        sprite_size: side of a sprite as a fraction of the shorter frame side, in (0, 1].
        speed: largest speed, in frame sides per step, in (0, 1].
        shape: ``block`` or ``disc``.
        opacity: 1 hides what is under a sprite; less blends it, in (0, 1].
    """

    num_sprites: int = 3
    sprite_size: float = 0.25
    speed: float = 0.06
    shape: str = "block"
    opacity: float = 1.0

    def __post_init__(self) -> None:
        check_int(self.num_sprites, "num_sprites", low=1)
        check_float(self.sprite_size, "sprite_size", low=1e-6, high=1.0)
        check_float(self.speed, "speed", low=1e-6, high=1.0)
        check_choice(self.shape, "shape", SHAPES)
        check_float(self.opacity, "opacity", low=1e-6, high=1.0)


class Overlay(NoiseWrapper):
    """Sprites drifting over the whole frame, the agent's region included.

    Args:
        env: an env with ``uint8[H, W, 3]`` observations.
        num_sprites, sprite_size, speed, shape, opacity: see :class:`OverlayConfig`.
        stream: see :class:`~exo_envs.noise.stream.NoiseWrapper`.
    """

    kind: ClassVar[str] = "overlay"

    def __init__(
        self,
        env: gym.Env,
        num_sprites: int = 3,
        sprite_size: float = 0.25,
        speed: float = 0.06,
        shape: str = "block",
        opacity: float = 1.0,
        stream: int = 0,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self,
            num_sprites=num_sprites,
            sprite_size=sprite_size,
            speed=speed,
            shape=shape,
            opacity=opacity,
            stream=stream,
        )
        super().__init__(env, stream)
        self.config = OverlayConfig(num_sprites, sprite_size, speed, shape, opacity)
        height, width = self.frame_shape
        self.side = max(1, round(self.config.sprite_size * min(height, width)))
        self._room = np.array([height - self.side, width - self.side], dtype=np.float64)
        self._max_speed = self.config.speed * min(height, width)
        centre = (np.arange(self.side) - (self.side - 1) / 2) / (self.side / 2)
        self._mask = (
            np.ones((self.side, self.side), dtype=bool)
            if self.config.shape == "block"
            else centre[:, None] ** 2 + centre[None, :] ** 2 <= 1.0 + 1e-9
        )
        n = self.config.num_sprites
        self._pos = np.zeros((n, 2))
        self._vel = np.zeros((n, 2))
        self._colours = np.zeros((n, 3), dtype=np.uint8)

    def _start(self, rng: np.random.Generator) -> None:
        n = self.config.num_sprites
        self._pos = rng.uniform(0.0, 1.0, size=(n, 2)) * self._room
        self._vel = rng.uniform(-1.0, 1.0, size=(n, 2)) * self._max_speed
        self._colours = rng.integers(40, 256, size=(n, 3)).astype(np.uint8)

    def _advance(self, rng: np.random.Generator) -> None:
        kick = rng.normal(0.0, 0.25 * self._max_speed, size=self._vel.shape)
        self._vel = np.clip(self._vel + kick, -self._max_speed, self._max_speed)
        pos = self._pos + self._vel
        # bounce: reflect what went past an edge back inside, and turn the velocity
        low, high = pos < 0.0, pos > self._room
        pos = np.where(low, -pos, np.where(high, 2.0 * self._room - pos, pos))
        self._vel = np.where(low | high, -self._vel, self._vel)
        self._pos = np.clip(pos, 0.0, self._room)

    def draw(self, frame: np.ndarray) -> np.ndarray:
        out = frame.copy()
        corners = np.rint(self._pos).astype(np.int64)
        alpha = self.config.opacity
        for (row, col), colour in zip(corners, self._colours, strict=True):
            patch = out[row : row + self.side, col : col + self.side]
            if alpha >= 1.0 and self.config.shape == "block":
                patch[...] = colour
            elif alpha >= 1.0:
                patch[self._mask] = colour
            else:
                mixed = (1.0 - alpha) * patch[self._mask] + alpha * colour
                patch[self._mask] = mixed.astype(np.uint8)
        return out

    def exo_state(self) -> np.ndarray:
        return np.rint(self._pos).ravel()
