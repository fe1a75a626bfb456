"""A pygame window for ``render_mode="human"``, and keyboard bindings for play.

pygame is imported only when a window is opened or keys are bound, so headless use
never needs it or a display.
Works with both ``pygame`` and ``pygame-ce`` (MiniGrid's dependency installs the latter
under the same module name): only their common API is used. Set
``SDL_VIDEODRIVER=dummy`` to run it without a screen.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from types import ModuleType

import numpy as np


def _pygame() -> ModuleType:
    """pygame, imported on first use and without its greeting on stdout."""
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    import pygame

    return pygame


GRID_MOVE_KEYS = {"K_UP": 0, "K_DOWN": 1, "K_LEFT": 2, "K_RIGHT": 3, "K_w": 0, "K_s": 1}
GRID_MOVE_KEYS |= {"K_a": 2, "K_d": 3}
"""Arrows and WASD for the four moves of :data:`exo_envs.grid.MOVE_NAMES` (up, down, left,
right), as :func:`key_bindings` takes them."""


def key_bindings(keys: Mapping[str, int]) -> dict[tuple[int, ...], int]:
    """``{pygame key name: action}`` as :func:`gymnasium.utils.play.play` takes it.

    Args:
        keys: pygame key constant names (``"K_UP"``, ``"K_1"``, ...) mapped to actions.

    Returns:
        ``{(key code,): action}``.

    Example:
        >>> key_bindings({"K_UP": 0, "K_SPACE": 4})
        {(1073741906,): 0, (32,): 4}
    """
    pygame = _pygame()

    unknown = [name for name in keys if not isinstance(getattr(pygame, name, None), int)]
    if unknown:
        raise ValueError(f"not pygame key names: {unknown} (use names such as 'K_UP', 'K_a')")
    return {(getattr(pygame, name),): int(action) for name, action in keys.items()}


def key_names(bindings: Mapping[tuple[int, ...], int]) -> dict[int, str]:
    """``{action: "key, key"}``: the keys bound to each action, as pygame names them.

    Example:
        >>> key_names(key_bindings({"K_UP": 0, "K_w": 0, "K_SPACE": 1}))
        {0: 'up, w', 1: 'space'}
    """
    pygame = _pygame()

    names: dict[int, list[str]] = {}
    for combination, action in bindings.items():
        label = "+".join(pygame.key.name(code) for code in combination)
        names.setdefault(int(action), []).append(label)
    return {action: ", ".join(labels) for action, labels in sorted(names.items())}


class HumanViewer:
    """Shows RGB frames in a window, scaled up so small observations stay visible."""

    def __init__(self, title: str, frame_shape: tuple[int, ...], min_height: int = 320) -> None:
        pygame = _pygame()

        self._pygame = pygame
        height, width = frame_shape[:2]
        self.scale = max(1, min_height // height)
        pygame.init()
        pygame.display.set_caption(title)
        self._screen = pygame.display.set_mode((width * self.scale, height * self.scale))
        self._clock = pygame.time.Clock()

    def show(self, frame: np.ndarray, fps: int) -> None:
        pygame = self._pygame
        pygame.event.pump()
        big = np.repeat(np.repeat(frame, self.scale, axis=0), self.scale, axis=1)
        surface = pygame.surfarray.make_surface(np.ascontiguousarray(big.transpose(1, 0, 2)))
        self._screen.blit(surface, (0, 0))
        pygame.display.flip()
        self._clock.tick(fps)

    def close(self) -> None:
        self._pygame.display.quit()
