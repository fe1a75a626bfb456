"""A pygame window for ``render_mode="human"``.

pygame is imported only when a window is opened, so headless use never needs a display.
Works with both ``pygame`` and ``pygame-ce`` (MiniGrid's dependency installs the latter
under the same module name): only their common API is used. Set
``SDL_VIDEODRIVER=dummy`` to run it without a screen.
"""

from __future__ import annotations

import numpy as np


class HumanViewer:
    """Shows RGB frames in a window, scaled up so small observations stay visible."""

    def __init__(self, title: str, frame_shape: tuple[int, ...], min_height: int = 320) -> None:
        import pygame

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
