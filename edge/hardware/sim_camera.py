"""SIMULATED cameras: frames rendered by the virtual rig, with a D800E's timing.

Timing (divided by the emulator's ``speed`` so it keeps pace with the twin):
after an exposure the sensor reads out for ``readout_ms`` before the camera can
expose again; the frame then crosses USB at ``download_mb_s``, one frame at a
time per camera, while later exposures go on. A fault option makes the n-th
download hang forever, as a wedged camera does; the runner's hard timeout ends it.
"""

from __future__ import annotations

import asyncio
import hashlib

from edge.config import CameraSection
from edge.hardware.interfaces import CapturedFrame, ShutterWindow
from edge.hardware.sim_world import SimulatedWorld
from processing.virtual_rig.routine import FrameSpec


class SimulatedCamera:
    """One SIMULATED camera (``left``, ``right`` or ``gloss``) looking at ``world``."""

    def __init__(
        self, name: str, world: SimulatedWorld, cfg: CameraSection, *, speed: float
    ) -> None:
        self._name = name
        self._world = world
        self._cfg = cfg
        self._speed = speed
        self._ready_at = 0.0  # loop time when the last readout ends
        self._usb = asyncio.Lock()
        self.downloads = 0
        self.attempt_key = 0

    @property
    def name(self) -> str:
        """Camera name."""
        return self._name

    async def arm(self, spec: FrameSpec) -> None:
        """Wait for the previous readout to end."""
        loop = asyncio.get_running_loop()
        wait = self._ready_at - loop.time()
        if wait > 0:
            await asyncio.sleep(wait)

    async def download(self, spec: FrameSpec, window: ShutterWindow) -> CapturedFrame:
        """Render the frame for the shutter window and take the simulated transfer time."""
        loop = asyncio.get_running_loop()
        readout = self._cfg.readout_ms / 1000.0 / self._speed
        self._ready_at = loop.time() + readout
        stage = self._world.stage_mm
        self.downloads += 1
        faults = self._cfg.faults
        if faults.hang_on_download == self.downloads and faults.camera == self._name:
            await asyncio.Event().wait()  # a wedged camera: never answers
        async with self._usb:
            started = loop.time()
            image = await asyncio.to_thread(
                self._world.render, spec, stage, window.seconds, self.attempt_key
            )
            transfer = image.nbytes / (self._cfg.download_mb_s * 1e6) / self._speed
            rest = readout + transfer - (loop.time() - started)
            if rest > 0:
                await asyncio.sleep(rest)
        digest = hashlib.sha256(image.tobytes()).hexdigest()
        return CapturedFrame(
            spec=spec,
            image=image,
            sha256=digest,
            exposure_s=round(window.seconds, 6),
            camera=self._name,
        )

    async def reset(self) -> None:
        """Nothing is queued in a simulated camera; the next readout starts fresh."""
        self._ready_at = 0.0
