"""Lighting: a slowly drifting brightness and colour tint (AR(1) processes), and pixel noise.

The brightness ``b`` and the three channel tints ``t_c`` each follow
``x' = rho * x + sqrt(1 - rho^2) * std * N(0, 1)`` (stationary standard deviation
``std``); the frame becomes ``frame * (1 + b) * (1 + t_c) + N(0, pixel_noise^2)``, clipped
to ``[0, 255]``. The gain is kept >= 0.1 so the scene never goes black.
``info["exo_state"]`` gets ``(b, t_r, t_g, t_b)``. The pixel noise is drawn as random
bytes through the 256-quantile table of ``N(0, 1)`` (standard deviation 0.997): 2.5x
faster than ``standard_normal`` at 48x48 (143 against 382 us a frame, measured on this
busy machine), the normal draws being most of a step.

Example:
    >>> import gymnasium as gym
    >>> from exo_envs.noise.pixels import Pixels
    >>> env = Lighting(Pixels(gym.make("CartPole-v1", render_mode="rgb_array")))
    >>> obs, info = env.reset(seed=0)
    >>> obs.dtype, info["exo_state"].shape
    (dtype('uint8'), (4,))
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist
from typing import ClassVar

import gymnasium as gym
import numpy as np

from exo_envs.noise.stream import NoiseWrapper
from exo_envs.validation import check_float

MIN_GAIN = 0.1
NORMAL_QUANTILES = np.array(
    [NormalDist().inv_cdf((i + 0.5) / 256) for i in range(256)], dtype=np.float32
)
"""``N(0, 1)`` at the 256 quantiles ``(i + 0.5) / 256``: a random byte indexes it."""


@dataclass(frozen=True)
class LightingConfig:
    """Settings of :class:`Lighting`.

    Attributes:
        brightness_std: stationary standard deviation of the brightness change, in [0, 1].
        tint_std: stationary standard deviation of each channel's tint, in [0, 1].
        rho: AR(1) coefficient, in [0, 1) (closer to 1: slower drift).
        pixel_noise: standard deviation of the per-pixel Gaussian noise, in [0, 128].
    """

    brightness_std: float = 0.25
    tint_std: float = 0.15
    rho: float = 0.97
    pixel_noise: float = 8.0

    def __post_init__(self) -> None:
        check_float(self.brightness_std, "brightness_std", low=0.0, high=1.0)
        check_float(self.tint_std, "tint_std", low=0.0, high=1.0)
        check_float(self.rho, "rho", low=0.0, high=0.9999)
        check_float(self.pixel_noise, "pixel_noise", low=0.0, high=128.0)


class Lighting(NoiseWrapper):
    """Drifting brightness and tint over the whole frame, plus per-pixel noise.

    Args:
        env: an env with ``uint8[H, W, 3]`` observations.
        brightness_std, tint_std, rho, pixel_noise: see :class:`LightingConfig`.
        stream: see :class:`~exo_envs.noise.stream.NoiseWrapper`.
    """

    kind: ClassVar[str] = "lighting"

    def __init__(
        self,
        env: gym.Env,
        brightness_std: float = 0.25,
        tint_std: float = 0.15,
        rho: float = 0.97,
        pixel_noise: float = 8.0,
        stream: int = 0,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self,
            brightness_std=brightness_std,
            tint_std=tint_std,
            rho=rho,
            pixel_noise=pixel_noise,
            stream=stream,
        )
        super().__init__(env, stream)
        self.config = LightingConfig(brightness_std, tint_std, rho, pixel_noise)
        c = self.config
        self._std = np.array([c.brightness_std, c.tint_std, c.tint_std, c.tint_std])
        self._innovation = math.sqrt(1.0 - c.rho**2) * self._std
        self._state = np.zeros(4)
        self._noise = np.zeros((*self.frame_shape, 3), dtype=np.float32)
        self._levels = NORMAL_QUANTILES * np.float32(self.config.pixel_noise)

    def _start(self, rng: np.random.Generator) -> None:
        self._state = rng.normal(0.0, 1.0, size=4) * self._std
        self._draw_pixel_noise(rng)

    def _advance(self, rng: np.random.Generator) -> None:
        self._state = self.config.rho * self._state + self._innovation * rng.normal(size=4)
        self._draw_pixel_noise(rng)

    def _draw_pixel_noise(self, rng: np.random.Generator) -> None:
        if self.config.pixel_noise > 0:
            draws = np.frombuffer(rng.bytes(self._noise.size), dtype=np.uint8)
            self._noise = np.take(self._levels, draws).reshape(self._noise.shape)

    def draw(self, frame: np.ndarray) -> np.ndarray:
        gain = np.maximum((1.0 + self._state[0]) * (1.0 + self._state[1:]), MIN_GAIN)
        lit = frame * gain.astype(np.float32)
        if self.config.pixel_noise > 0:
            lit += self._noise
        np.clip(lit, 0.0, 255.0, out=lit)
        return lit.astype(np.uint8)

    def exo_state(self) -> np.ndarray:
        return self._state.copy()
