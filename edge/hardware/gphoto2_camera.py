"""A real DSLR through gphoto2, each capture in a child process with a hard timeout.

The camera is in bulb mode on the controller's shutter cable: the firmware's
``SHUT`` line makes the exposure. ``arm`` starts a worker process
(``python -m edge.hardware.gphoto2_worker``) that opens the camera and waits for
the new file; ``download`` waits for that worker at most ``timeout_s`` and
kills it otherwise, so a hung camera or USB stack cannot hang the service.
Needs the optional extra ``camera`` (python-gphoto2); NEF files also need rawpy.
UNTESTED here: no camera is attached to the test machine.
"""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import json
import sys
import tempfile
from collections import deque
from pathlib import Path

import numpy as np
import numpy.typing as npt

from edge.hardware.interfaces import CameraFailed, CameraTimeout, CapturedFrame, ShutterWindow
from processing.virtual_rig.routine import FrameSpec


class Gphoto2Camera:
    """One DSLR on gphoto2 port ``port`` (e.g. ``usb:001,004``)."""

    def __init__(self, name: str, port: str, *, timeout_s: float, workdir: Path | None = None):
        self._name, self._port, self._timeout_s = name, port, timeout_s
        self._dir = workdir or Path(tempfile.mkdtemp(prefix=f"paintscan-{name}-"))
        self._workers: deque[tuple[asyncio.subprocess.Process, Path]] = deque()
        self._n = 0

    @property
    def name(self) -> str:
        """Camera name."""
        return self._name

    async def arm(self, spec: FrameSpec) -> None:
        """Start a worker that waits for the file of the next exposure."""
        self._n += 1
        out = self._dir / f"{self._n:06d}"
        proc = await asyncio.create_subprocess_exec(
            sys.executable,
            "-m",
            "edge.hardware.gphoto2_worker",
            "--port",
            self._port,
            "--out",
            str(out),
            "--timeout",
            str(self._timeout_s),
            stdout=asyncio.subprocess.PIPE,
            stderr=asyncio.subprocess.PIPE,
        )
        self._workers.append((proc, out))

    async def download(self, spec: FrameSpec, window: ShutterWindow) -> CapturedFrame:
        """The worker's file, decoded to raw DN; ``CameraTimeout`` after ``timeout_s``."""
        if not self._workers:
            raise CameraFailed(f"camera {self._name}: download without arm")
        proc, _out = self._workers.popleft()
        try:
            stdout, stderr = await asyncio.wait_for(proc.communicate(), self._timeout_s)
        except TimeoutError:
            proc.kill()
            await proc.wait()
            raise CameraTimeout(
                f"camera {self._name} ({self._port}): no frame within {self._timeout_s:g} s"
            ) from None
        if proc.returncode != 0:
            raise CameraFailed(
                f"camera {self._name} ({self._port}): {stderr.decode(errors='replace').strip()}"
            )
        info = json.loads(stdout)
        path = Path(info["path"])
        image = await asyncio.to_thread(decode_raw, path)
        path.unlink(missing_ok=True)
        return CapturedFrame(
            spec=spec,
            image=image,
            sha256=hashlib.sha256(image.tobytes()).hexdigest(),
            exposure_s=round(window.seconds, 6),
            camera=self._name,
        )

    async def reset(self) -> None:
        """Kill waiting workers."""
        while self._workers:
            proc, _ = self._workers.popleft()
            with contextlib.suppress(ProcessLookupError):
                proc.kill()
            await proc.wait()


def decode_raw(path: Path) -> npt.NDArray[np.uint16]:
    """Raw DN of a camera file: a 16-bit TIFF as is, a NEF demosaiced linearly by rawpy."""
    if path.suffix.lower() in (".tif", ".tiff"):
        import tifffile

        arr = tifffile.imread(path)
    else:
        try:
            import rawpy
        except ImportError as exc:
            raise CameraFailed(f"{path.name}: decoding raw files needs rawpy") from exc
        with rawpy.imread(str(path)) as raw:
            arr = raw.postprocess(
                gamma=(1, 1), no_auto_bright=True, output_bps=16, use_camera_wb=False
            )
    if arr.dtype != np.uint16:
        raise CameraFailed(f"{path.name}: {arr.dtype} image, expected uint16")
    return np.ascontiguousarray(arr)
