"""A real DSLR through gphoto2: one camera session in a child process, frames in exposure order.

The camera is in bulb mode on the controller's shutter cable: the firmware's
``SHUT`` line makes the exposure. The first ``arm`` starts a worker process
(``python -m edge.hardware.gphoto2_worker``, protocol in its docstring) that opens
the camera once, as gphoto2 allows one process per camera, and downloads every
new file in turn. ``download`` takes the next file: a camera writes its frames
in the order it exposed them, one at a time over USB.

Timeouts: the worker must open the camera within ``timeout_s``; after that the
runner owns each frame's clock (``edge.scan.capture._download``: it starts when
this camera's previous download is over, so a frame's queue time never counts).
``reset`` (after a fault, and when the session ends) kills the worker, so a hung
camera or USB stack cannot hang the service; the next ``arm`` opens a new session.
Needs the optional extra ``camera`` (python-gphoto2); NEF files also need rawpy.
UNTESTED against a camera here: the process handling is tested with a SIMULATED
worker (``tests/edge/test_gphoto2_camera.py``).
"""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import json
import shutil
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from edge.hardware.interfaces import CameraFailed, CameraTimeout, CapturedFrame, ShutterWindow
from processing.virtual_rig.routine import FrameSpec


@dataclass(frozen=True)
class _SessionEnded:
    """The worker's end, queued after its last file."""

    reason: str


class Gphoto2Camera:
    """One DSLR on gphoto2 port ``port`` (e.g. ``usb:001,004``).

    ``worker_command`` is the worker's argv without ``--out-dir`` (default: this
    package's gphoto2 worker on ``port``); tests pass a SIMULATED worker.
    """

    def __init__(
        self,
        name: str,
        port: str,
        *,
        timeout_s: float,
        workdir: Path | None = None,
        worker_command: Sequence[str] | None = None,
    ):
        self._name, self._port, self._timeout_s = name, port, timeout_s
        self._dir = workdir or Path(tempfile.mkdtemp(prefix=f"paintscan-{name}-"))
        self._command = list(
            worker_command or (sys.executable, "-m", "edge.hardware.gphoto2_worker", "--port", port)
        )
        self._proc: asyncio.subprocess.Process | None = None
        self._reader: asyncio.Task[None] | None = None
        self._files: asyncio.Queue[Path | _SessionEnded] = asyncio.Queue()
        self._sessions = 0

    @property
    def name(self) -> str:
        """Camera name."""
        return self._name

    @property
    def worker_pid(self) -> int | None:
        """The running session's process id (None between sessions)."""
        alive = self._proc is not None and self._proc.returncode is None
        return self._proc.pid if alive and self._proc is not None else None

    async def arm(self, spec: FrameSpec) -> None:
        """Make sure a camera session is open; its worker takes the next exposures' files."""
        if self.worker_pid is None:
            await self._open_session()

    async def download(self, spec: FrameSpec, window: ShutterWindow) -> CapturedFrame:
        """The camera's next file, decoded to raw DN (the runner's clock bounds the wait)."""
        if self._proc is None:
            raise CameraFailed(f"camera {self._name}: download without arm")
        item = await self._files.get()
        if isinstance(item, _SessionEnded):
            self._files.put_nowait(item)  # every later download fails the same way
            raise CameraFailed(f"camera {self._name} ({self._port}): {item.reason}")
        try:
            image = await asyncio.to_thread(decode_raw, item)
        finally:
            item.unlink(missing_ok=True)
        return CapturedFrame(
            spec=spec,
            image=image,
            sha256=hashlib.sha256(image.tobytes()).hexdigest(),
            exposure_s=round(window.seconds, 6),
            camera=self._name,
        )

    async def reset(self) -> None:
        """End the session: close the worker's stdin, kill it, drop undelivered files."""
        proc, reader = self._proc, self._reader
        self._proc = self._reader = None
        if proc is not None:
            if proc.stdin is not None:
                proc.stdin.close()
            with contextlib.suppress(ProcessLookupError):
                proc.kill()
            await proc.wait()
        if reader is not None:
            reader.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await reader
        while not self._files.empty():
            item = self._files.get_nowait()
            if isinstance(item, Path):
                item.unlink(missing_ok=True)

    async def _open_session(self) -> None:
        await self.reset()
        self._files = asyncio.Queue()
        self._sessions += 1
        out = self._dir / f"session{self._sessions:03d}"
        shutil.rmtree(out, ignore_errors=True)
        out.mkdir(parents=True)
        proc = await asyncio.create_subprocess_exec(
            *self._command,
            "--out-dir",
            str(out),
            stdin=asyncio.subprocess.PIPE,
            stdout=asyncio.subprocess.PIPE,
            stderr=asyncio.subprocess.PIPE,
        )
        self._proc = proc
        ready: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        self._reader = asyncio.create_task(self._read(proc, ready))
        try:
            async with asyncio.timeout(self._timeout_s):
                await asyncio.shield(ready)
        except TimeoutError:
            await self.reset()
            raise CameraTimeout(
                f"camera {self._name} ({self._port}): not open within {self._timeout_s:g} s"
            ) from None
        except CameraFailed:
            await self.reset()
            raise

    async def _read(self, proc: asyncio.subprocess.Process, ready: asyncio.Future[None]) -> None:
        """The worker's lines: ready, then one file per frame; its end is queued last."""
        assert proc.stdout is not None and proc.stderr is not None
        error = ""
        while line := await proc.stdout.readline():
            try:
                msg = json.loads(line)
            except ValueError:
                error = f"worker printed {line[:80]!r}"
                continue
            if msg.get("ready") and not ready.done():
                ready.set_result(None)
            elif "file" in msg:
                self._files.put_nowait(Path(msg["file"]))
            elif "error" in msg:
                error = str(msg["error"])
        stderr = (await proc.stderr.read()).decode(errors="replace").strip()
        code = await proc.wait()
        last = error or (stderr.splitlines()[-1] if stderr else "")
        reason = f"camera session ended (exit {code})" + (f": {last}" if last else "")
        if not ready.done():
            ready.set_exception(CameraFailed(f"camera {self._name} ({self._port}): {reason}"))
        self._files.put_nowait(_SessionEnded(reason))


def decode_raw(path: Path) -> npt.NDArray[np.uint16]:
    """Raw DN of a camera file: a 16-bit TIFF as is, a NEF demosaiced linearly by rawpy."""
    try:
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
    except CameraFailed:
        raise
    except Exception as exc:  # any decoder's error: the file is unreadable
        raise CameraFailed(f"{path.name}: unreadable camera file ({exc})") from exc
    if arr.dtype != np.uint16:
        raise CameraFailed(f"{path.name}: {arr.dtype} image, expected uint16")
    return np.ascontiguousarray(arr)
