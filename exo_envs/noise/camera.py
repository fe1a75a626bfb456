"""Camera: jitter and a slow shift of the crop.

The frame is padded by its edge pixels and cropped back to its size at an offset that is
the sum of a slow AR(1) drift (stationary standard deviation ``drift / 2``, clipped to
``+-drift`` pixels) and an independent jitter, uniform in ``[-jitter, jitter]`` each step.
``info["exo_state"]`` gets the offset (rows, columns).

Example:
    >>> import gymnasium as gym
    >>> from exo_envs.noise.pixels import Pixels
    >>> env = Camera(Pixels(gym.make("CartPole-v1", render_mode="rgb_array")), jitter=1)
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, info["exo_state"].shape
    ((48, 48, 3), (2,))
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import cv2
import gymnasium as gym
import numpy as np

from exo_envs.noise.stream import NoiseWrapper
from exo_envs.validation import check_float, check_int


@dataclass(frozen=True)
class CameraConfig:
    """Settings of :class:`Camera`.

    Attributes:
        jitter: largest per-step jitter in pixels (>= 0).
        drift: largest slow shift of the crop in pixels (>= 0).
        rho: AR(1) coefficient of the drift, in [0, 1).
    """

    jitter: int = 1
    drift: int = 3
    rho: float = 0.95

    def __post_init__(self) -> None:
        check_int(self.jitter, "jitter", low=0)
        check_int(self.drift, "drift", low=0)
        check_float(self.rho, "rho", low=0.0, high=0.9999)


class Camera(NoiseWrapper):
    """Shift the view by a slowly drifting offset plus per-step jitter.

    Args:
        env: an env with ``uint8[H, W, 3]`` observations.
        jitter, drift, rho: see :class:`CameraConfig`.
        stream: see :class:`~exo_envs.noise.stream.NoiseWrapper`.

    Raises:
        ValueError: ``jitter + drift`` is not smaller than half the frame.
    """

    kind: ClassVar[str] = "camera"

    def __init__(
        self, env: gym.Env, jitter: int = 1, drift: int = 3, rho: float = 0.95, stream: int = 0
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self, jitter=jitter, drift=drift, rho=rho, stream=stream
        )
        super().__init__(env, stream)
        self.config = CameraConfig(jitter, drift, rho)
        self.margin = self.config.jitter + self.config.drift
        if 2 * self.margin >= min(self.frame_shape):
            raise ValueError(
                f"jitter + drift must be < half the frame side {min(self.frame_shape)}, got "
                f"{self.margin}: lower them or use a larger Pixels size"
            )
        self._innovation = math.sqrt(1.0 - self.config.rho**2) * self.config.drift / 2
        self._drift = np.zeros(2)
        self._offset = np.zeros(2, dtype=np.int64)

    def _start(self, rng: np.random.Generator) -> None:
        self._drift = np.clip(rng.normal(0.0, self.config.drift / 2, size=2), *self._bounds)
        self._jitter(rng)

    def _advance(self, rng: np.random.Generator) -> None:
        step = self._innovation * rng.normal(size=2)
        self._drift = np.clip(self.config.rho * self._drift + step, *self._bounds)
        self._jitter(rng)

    @property
    def _bounds(self) -> tuple[float, float]:
        return -float(self.config.drift), float(self.config.drift)

    def _jitter(self, rng: np.random.Generator) -> None:
        shake = rng.integers(-self.config.jitter, self.config.jitter + 1, size=2)
        self._offset = np.rint(self._drift).astype(np.int64) + shake

    def draw(self, frame: np.ndarray) -> np.ndarray:
        m = self.margin
        if m == 0:
            return frame.copy()
        padded = cv2.copyMakeBorder(frame, m, m, m, m, cv2.BORDER_REPLICATE)
        row, col = m + self._offset
        height, width = self.frame_shape
        return np.ascontiguousarray(padded[row : row + height, col : col + width])

    def exo_state(self) -> np.ndarray:
        return self._offset.astype(np.float64)
