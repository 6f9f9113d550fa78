"""The Protocols the scan runner needs from cameras, the projector and the controller."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

from edge.device.events import Notice
from edge.device.info import DeviceInfo
from processing.virtual_rig.routine import FrameSpec
from protocol.messages import Keepalive, Reply, Status


class HardwareError(Exception):
    """Base of the hardware errors (cameras, projector)."""


class CameraTimeout(HardwareError):  # noqa: N818 - reads as the fault it is
    """A camera did not deliver a frame within its hard timeout."""


class CameraFailed(HardwareError):  # noqa: N818
    """A camera reported an error or delivered an unreadable frame."""


@dataclass(frozen=True)
class ShutterWindow:
    """When the firmware held a camera's shutter line open: µs on the controller clock."""

    boot: int
    t0_us: int
    t1_us: int

    @property
    def seconds(self) -> float:
        """The exposure the shutter line gave, s."""
        return (self.t1_us - self.t0_us) / 1e6


@dataclass(frozen=True)
class CapturedFrame:
    """One downloaded frame.

    ``image`` is raw DN, (H, W) or (H, W, 3) uint16, rows top to bottom;
    ``sha256`` is the camera driver's digest of the image bytes as received;
    ``exposure_s`` the exposure the camera reports in its metadata.
    """

    spec: FrameSpec
    image: npt.NDArray[np.uint16]
    sha256: str
    exposure_s: float
    camera: str


class Camera(Protocol):
    """One camera whose shutter is opened by the controller's shutter line."""

    @property
    def name(self) -> str:
        """``left``, ``right`` or ``gloss``."""
        ...

    async def arm(self, spec: FrameSpec) -> None:
        """Be ready for the next exposure (returns once the previous readout is done)."""
        ...

    async def download(self, spec: FrameSpec, window: ShutterWindow) -> CapturedFrame:
        """The frame exposed in ``window``. May raise ``CameraTimeout`` or ``CameraFailed``."""
        ...

    async def reset(self) -> None:
        """Recover after a failure (drop queued frames, reopen the link)."""
        ...


class Projector(Protocol):
    """The fringe projector's picture (its light is switched by the controller's PROJ line)."""

    async def show(self, spec: FrameSpec | None) -> None:
        """Display ``spec``'s fringe pattern, white for a colour frame, black for None."""
        ...

    async def close(self) -> None:
        """Blank the output and release the display."""
        ...


class Controller(Protocol):
    """What the runner uses of ``edge.device.DeviceClient``."""

    @property
    def boot(self) -> int | None:
        """Boot counter of the last HELLO."""
        ...

    @property
    def info(self) -> DeviceInfo | None:
        """The last HELLO reply."""
        ...

    async def hello(self) -> DeviceInfo:
        """Send HELLO."""
        ...

    async def request(
        self,
        verb: str,
        *args: str,
        timeout: float | None = None,
        check: bool = True,
        on_progress: Callable[[Keepalive], None] | None = None,
    ) -> Reply:
        """One request and its final reply."""
        ...

    async def status(self, *, timeout: float | None = None) -> Status:
        """Real-time status."""
        ...

    async def resume(self, *, timeout: float | None = None) -> bool:
        """Real-time resume."""
        ...

    async def stop(self) -> None:
        """Real-time stop."""
        ...

    def add_listener(self, listener: Callable[[Notice], None]) -> Callable[[], None]:
        """Call ``listener`` for each ev/al/st line."""
        ...
