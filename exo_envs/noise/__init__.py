"""Exogenous noise for any Gymnasium env: composable wrappers over ``uint8[H, W, 3]`` frames.

* :class:`~exo_envs.noise.pixels.Pixels` turns an env into frames (``rgb_array`` render, an
  image observation, or a ``Dict`` with an image), resized with OpenCV, with an optional
  frame cache keyed by ``info["endo_state"]`` (``info["frame_state"]`` where reported);
* one module per noise kind, each a wrapper with a typed config and its own random stream
  (:mod:`~exo_envs.noise.stream`): ``panel``, ``overlay``, ``background``, ``lighting``,
  ``camera``, and ``shift`` (a distribution shift at a chosen step);
* :func:`~exo_envs.noise.stack.add_noise` applies a list of them from JSON-able specs.

The modules load on first use (PEP 562): ``import exo_envs.noise`` imports no cv2.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from exo_envs.lazy import lazy_exports

if TYPE_CHECKING:
    from exo_envs.noise.background import Background, BackgroundConfig
    from exo_envs.noise.camera import Camera, CameraConfig
    from exo_envs.noise.lighting import Lighting, LightingConfig
    from exo_envs.noise.overlay import Overlay, OverlayConfig
    from exo_envs.noise.panel import Panel, PanelConfig
    from exo_envs.noise.pixels import Pixels, PixelsConfig
    from exo_envs.noise.shift import Shift, ShiftConfig
    from exo_envs.noise.stack import NOISE_KINDS, add_noise
    from exo_envs.noise.stream import NoiseWrapper

_LAZY: dict[str, str] = {
    "Background": "exo_envs.noise.background",
    "BackgroundConfig": "exo_envs.noise.background",
    "Camera": "exo_envs.noise.camera",
    "CameraConfig": "exo_envs.noise.camera",
    "Lighting": "exo_envs.noise.lighting",
    "LightingConfig": "exo_envs.noise.lighting",
    "NOISE_KINDS": "exo_envs.noise.stack",
    "NoiseWrapper": "exo_envs.noise.stream",
    "Overlay": "exo_envs.noise.overlay",
    "OverlayConfig": "exo_envs.noise.overlay",
    "Panel": "exo_envs.noise.panel",
    "PanelConfig": "exo_envs.noise.panel",
    "Pixels": "exo_envs.noise.pixels",
    "PixelsConfig": "exo_envs.noise.pixels",
    "Shift": "exo_envs.noise.shift",
    "ShiftConfig": "exo_envs.noise.shift",
    "add_noise": "exo_envs.noise.stack",
}

__all__ = [
    "NOISE_KINDS",
    "Background",
    "BackgroundConfig",
    "Camera",
    "CameraConfig",
    "Lighting",
    "LightingConfig",
    "NoiseWrapper",
    "Overlay",
    "OverlayConfig",
    "Panel",
    "PanelConfig",
    "Pixels",
    "PixelsConfig",
    "Shift",
    "ShiftConfig",
    "add_noise",
]


__getattr__, __dir__ = lazy_exports(__name__, _LAZY, globals())
