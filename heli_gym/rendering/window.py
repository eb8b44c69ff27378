"""A pygame window showing frames of :func:`heli_gym.rendering.frame.draw_frame` (``render_mode="human"``)."""

from __future__ import annotations

import os
from typing import Any

import numpy as np

__all__ = ["HumanWindow"]

_INSTALL_HINT = 'pip install "sb3-pilco[render]"'


def _require_pygame() -> Any:
    """Import pygame, or explain how to install the rendering extra.

    :return: the ``pygame`` module.
    :raises gymnasium.error.DependencyNotInstalled: if pygame is not installed.
    """
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        import pygame
    except ImportError as e:
        from gymnasium.error import DependencyNotInstalled

        raise DependencyNotInstalled(
            f"render_mode='human' needs pygame, which is not installed; run `{_INSTALL_HINT}`."
        ) from e
    return pygame


class HumanWindow:
    """A window that displays RGB frames at a fixed rate.

    The window opens on construction. Frames of another size are scaled to the window. Closing the window
    with the mouse, or calling :meth:`close`, ends it; later :meth:`show` calls do nothing. Under
    ``SDL_VIDEODRIVER=dummy`` it works without a display (as in the tests).

    :param width: window width in pixels.
    :param height: window height in pixels.
    :param fps: frames per second; :meth:`show` waits so frames are not shown faster (0 disables waiting).
        The default 10 matches the 0.1 s control period (spec §4), i.e. real time.
    :param title: window title.
    :raises gymnasium.error.DependencyNotInstalled: if pygame is missing.
    :raises ValueError: for a non-positive size or a negative ``fps``.
    """

    def __init__(self, width: int, height: int, fps: float = 10, title: str = "HeliCompetition") -> None:
        if int(width) <= 0 or int(height) <= 0:
            raise ValueError(f"width and height must be positive, got {width} x {height}.")
        if fps < 0:
            raise ValueError(f"fps must be non-negative, got {fps}.")
        self._pygame = _require_pygame()
        self.width, self.height, self.fps = int(width), int(height), float(fps)
        self._pygame.display.init()
        self._screen = self._pygame.display.set_mode((self.width, self.height))
        self._pygame.display.set_caption(title)
        self._clock = self._pygame.time.Clock()
        self._open = True

    @property
    def is_open(self) -> bool:
        """Whether the window is still open."""
        return self._open

    def show(self, frame: np.ndarray) -> None:
        """Display one frame and wait for the frame rate.

        :param frame: RGB image ``[H x W x 3]``, dtype uint8.
        :raises ValueError: if the frame is not an ``H x W x 3`` array.
        """
        frame = np.asarray(frame)
        if frame.ndim != 3 or frame.shape[2] != 3:
            raise ValueError(f"frame must have shape (H, W, 3), got {frame.shape}.")
        if not self._open:
            return
        pg = self._pygame
        for event in pg.event.get():
            if event.type == pg.QUIT:
                self.close()
                return
        surface = pg.surfarray.make_surface(np.ascontiguousarray(frame.astype(np.uint8).swapaxes(0, 1)))
        if surface.get_size() != (self.width, self.height):
            surface = pg.transform.smoothscale(surface, (self.width, self.height))
        self._screen.blit(surface, (0, 0))
        pg.display.flip()
        if self.fps > 0:
            self._clock.tick(self.fps)

    def close(self) -> None:
        """Close the window; calling it again does nothing."""
        if not self._open:
            return
        self._open = False
        self._pygame.display.quit()
