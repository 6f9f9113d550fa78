"""The real projector: fullscreen fringes on a display without an X server (pygame-ce, KMSDRM).

pygame calls block, so they run on one dedicated thread. Patterns follow the
virtual rig's convention (processing/virtual_rig/routine.py):
``I = 0.5 + 0.5 cos(2π x / period + 2π step / n_steps)``, x the projector column
(``v`` fringes) or row (``h`` fringes), pixel centres at integers.
Needs the optional extra ``projector``. UNTESTED here: no display is attached.
"""

from __future__ import annotations

import asyncio
import os
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
import numpy.typing as npt

from edge.hardware.interfaces import HardwareError
from processing.virtual_rig.routine import FrameSpec


def fringe_image(spec: FrameSpec | None, width: int, height: int) -> npt.NDArray[np.uint8]:
    """The (height, width, 3) uint8 picture for ``spec``: fringes, white, or black for None."""
    if spec is None:
        return np.zeros((height, width, 3), np.uint8)
    if spec.kind != "fringe":
        return np.full((height, width, 3), 255, np.uint8)
    assert spec.period_px is not None and spec.step is not None and spec.n_steps is not None
    if spec.direction == "v":
        x = np.broadcast_to(np.arange(width, dtype=np.float64)[None, :], (height, width))
    else:
        x = np.broadcast_to(np.arange(height, dtype=np.float64)[:, None], (height, width))
    phase = 2 * np.pi * x / spec.period_px + 2 * np.pi * spec.step / spec.n_steps
    grey = np.round(255 * (0.5 + 0.5 * np.cos(phase))).astype(np.uint8)
    return np.repeat(grey[:, :, None], 3, axis=2)


class KmsdrmProjector:
    """Fullscreen output on display ``display`` through SDL's KMSDRM video driver."""

    def __init__(self, *, display: int = 0) -> None:
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="projector")
        self._display = display
        self._screen: Any = None

    def _open(self) -> None:
        os.environ.setdefault("SDL_VIDEODRIVER", "kmsdrm")  # SDL reads it; no X server
        try:
            import pygame
        except ImportError as exc:
            raise HardwareError(
                "the projector needs pygame-ce: pip install 'paintscan[projector]'"
            ) from exc
        pygame.display.init()
        pygame.mouse.set_visible(False)
        self._screen = pygame.display.set_mode((0, 0), pygame.FULLSCREEN, display=self._display)

    def _show(self, spec: FrameSpec | None) -> None:
        import pygame

        if self._screen is None:
            self._open()
        w, h = self._screen.get_size()
        img = fringe_image(spec, w, h)
        pygame.surfarray.blit_array(self._screen, img.transpose(1, 0, 2))
        pygame.display.flip()

    async def show(self, spec: FrameSpec | None) -> None:
        """Display the pattern; returns after the flip."""
        await asyncio.get_running_loop().run_in_executor(self._pool, self._show, spec)

    async def close(self) -> None:
        """Blank and close the display."""

        def _close() -> None:
            if self._screen is not None:
                import pygame

                self._show(None)
                pygame.display.quit()
                self._screen = None

        await asyncio.get_running_loop().run_in_executor(self._pool, _close)
        self._pool.shutdown(wait=False)
