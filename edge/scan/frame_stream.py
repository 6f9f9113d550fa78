"""One tile attempt's frames, verified and written as each download completes.

The capture hands every download to the tile's ``TileStream`` as it starts.
The stream takes each frame the moment its camera delivers it (in whatever
order the cameras finish), verifies it, writes it into the tile's temporary
folder (``ArchiveWriter.begin_tile``) and lets it go, so the edge holds about
one frame per camera instead of whole tiles. Once the capture has ended and
every planned frame is written, the tile is committed (one rename), re-hashed
from disk, and only then journaled done. A failed download or frame aborts the
attempt: the folder is deleted (a crash leaves it in ``tiles/.partial``, which
resume deletes) and the runner captures the tile again.

A frame added with ``hold=True`` (a metered tile's colour frames) is verified
but not written: ``verified(name)`` gives it to the capture, which meters the
tile from it and then ``keep``s it (written like any other) or ``discard``s it
(a clipped colour frame, taken again shorter under the same name).
"""

from __future__ import annotations

import asyncio
import hashlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TypeVar

import numpy as np

from edge.hardware.interfaces import CapturedFrame, ShutterWindow
from edge.journal import Journal
from edge.scan.errors import FrameInvalid
from processing.archive.models import FrameMeta, TileCapture
from processing.archive.writer import ArchiveWriter, TileWrite
from processing.virtual_rig.routine import FrameSpec

T = TypeVar("T")


@dataclass(frozen=True)
class TileSink:
    """Where verified frames go: the archive, the journal, and what each frame must be."""

    writer: ArchiveWriter
    journal: Journal
    metas: Mapping[str, FrameMeta]
    shapes: Mapping[str, tuple[int, ...]]
    tolerance: float

    def meta_for(self, spec: FrameSpec) -> FrameMeta:
        """The metadata of ``spec`` as exposed (a metered tile's exposure, not the plan's)."""
        planned = self.metas[spec.name]
        if spec.exposure_s == planned.exposure_s:
            return planned
        return planned.model_copy(update={"exposure_s": float(spec.exposure_s)})


def verify_frame(
    frame: CapturedFrame,
    *,
    shape: tuple[int, ...],
    window: ShutterWindow,
    tolerance: float,
    bits: int,
) -> None:
    """Check one downloaded frame before it may count: size, checksum, exposure, range.

    Raises
    ------
    FrameInvalid
        Naming the frame and what is wrong.
    """
    spec, img = frame.spec, frame.image
    name = spec.name
    if tuple(img.shape) != shape or str(img.dtype) != "uint16":
        raise FrameInvalid(
            f"frame {name}: got {img.dtype}{tuple(img.shape)}, planned uint16{shape}"
        )
    # Hash the array's own buffer: tobytes() would copy a whole frame.
    digest = hashlib.sha256(np.ascontiguousarray(img).data).hexdigest()
    if digest != frame.sha256:
        raise FrameInvalid(f"frame {name}: checksum differs from the camera's (corrupted)")
    planned = spec.exposure_s
    for what, value in (("shutter line", window.seconds), ("camera", frame.exposure_s)):
        if abs(value - planned) > tolerance * planned + 1e-3:
            raise FrameInvalid(
                f"frame {name}: {what} exposure {value:.4f} s, planned {planned:.4f} s"
            )
    if img.size and int(img.max()) > (1 << bits) - 1:
        raise FrameInvalid(f"frame {name}: value {int(img.max())} exceeds {bits} bits")


async def _in_thread(fn: Callable[..., T], *args: object) -> T:
    """``fn(*args)`` in a worker thread; if cancelled, return only after the thread has ended.

    The thread owns the tile's folder while it runs, so the folder must not be
    deleted under it.
    """
    fut = asyncio.ensure_future(asyncio.to_thread(fn, *args))
    try:
        return await asyncio.shield(fut)
    except asyncio.CancelledError:
        await asyncio.wait({fut})
        if not fut.cancelled():
            fut.exception()  # retrieved: the cancellation is what propagates
        raise


class TileStream:
    """The frames of one tile attempt, from download to a committed, journaled tile.

    Make it when the attempt starts (it begins the tile's folder at once); call
    ``add`` for each download as it starts and ``close`` with the capture record
    when the last exposure is over; await ``task``. ``downloaded`` is set once
    every download has ended (the camera wait of the runner's cycle).
    """

    def __init__(self, sink: TileSink, tile_id: str, attempt: int) -> None:
        self._sink = sink
        self.tile_id, self.attempt = tile_id, attempt
        self._arrivals: asyncio.Queue[asyncio.Task[CapturedFrame] | str | None] = asyncio.Queue()
        self._pending: dict[asyncio.Task[CapturedFrame], FrameSpec] = {}
        self._windows: dict[str, ShutterWindow] = {}
        self._hold: set[str] = set()
        self._held: dict[str, CapturedFrame] = {}
        self._verified: dict[str, asyncio.Future[CapturedFrame]] = {}
        self._checks: set[asyncio.Task[None]] = set()
        self._record: TileCapture | None = None
        self.downloaded = asyncio.Event()
        self.task: asyncio.Task[None] = asyncio.create_task(self._run())

    def add(
        self,
        spec: FrameSpec,
        window: ShutterWindow,
        download: asyncio.Task[CapturedFrame],
        *,
        hold: bool = False,
    ) -> None:
        """Take the download of ``spec``, exposed in ``window`` (``hold``: see the module)."""
        if self.task.done():  # the attempt has already failed: the frame is not wanted
            download.cancel()
            return
        self._windows[spec.name] = window
        self._pending[download] = spec
        if hold:
            self._hold.add(spec.name)
            self._verified[spec.name] = asyncio.get_running_loop().create_future()
        download.add_done_callback(self._arrived)

    def verified(self, name: str) -> asyncio.Future[CapturedFrame]:
        """The held frame ``name`` once downloaded and verified (fails if the attempt does)."""
        return self._verified[name]

    def keep(self, name: str) -> None:
        """Write the held frame ``name`` (after ``verified``)."""
        self._arrivals.put_nowait(name)

    def discard(self, name: str) -> None:
        """Forget the held frame ``name``: it is taken again (``add`` it anew)."""
        self._held.pop(name, None)
        self._hold.discard(name)
        self._verified.pop(name, None)

    def close(self, record: TileCapture) -> None:
        """The capture is over: no more downloads; ``record`` goes into tile.json."""
        self._record = record
        self._arrivals.put_nowait(None)
        self._note_downloaded()

    async def abandon(self) -> None:
        """Give the attempt up: stop the downloads, delete the folder, wait for both."""
        self._cancel_downloads()
        self.task.cancel()
        await asyncio.wait({self.task, *self._checks})
        if not self.task.cancelled():
            self.task.exception()  # retrieved; the caller reports its own failure

    def _arrived(self, download: asyncio.Task[CapturedFrame]) -> None:
        self._arrivals.put_nowait(download)
        self._note_downloaded()

    def _note_downloaded(self) -> None:
        if self._record is not None and all(t.done() for t in self._pending):
            self.downloaded.set()

    def _cancel_downloads(self) -> None:
        for t in self._pending:
            t.cancel()

    async def _run(self) -> None:
        sink = self._sink
        try:
            tile = await self._begin_tile()
            try:
                await self._write_frames(tile)
                missing = tile.missing
                if missing:
                    raise FrameInvalid(f"frame {missing[0]}: never exposed")
                assert self._record is not None
                await _in_thread(tile.commit, self._record)
            finally:
                await _in_thread(tile.abort)  # nothing once committed
            ok = await _in_thread(sink.writer.tile_done, self.tile_id)
            if not ok:
                raise FrameInvalid(f"tile {self.tile_id}: written but fails its on-disk checksums")
            sink.journal.mark_done(self.tile_id, attempt=self.attempt)
        except BaseException as exc:
            self._cancel_downloads()
            for fut in self._verified.values():
                if fut.done():
                    continue
                if isinstance(exc, Exception):
                    fut.set_exception(exc)
                    fut.exception()  # retrieved here; the stream's own failure is reported
                else:
                    fut.cancel()
            raise
        finally:
            self._held.clear()
            self.downloaded.set()

    async def _begin_tile(self) -> TileWrite:
        """``begin_tile`` in a thread; cancelled meanwhile, the folder it made is removed."""
        fut = asyncio.ensure_future(asyncio.to_thread(self._sink.writer.begin_tile, self.tile_id))
        try:
            return await asyncio.shield(fut)
        except asyncio.CancelledError:
            await asyncio.wait({fut})
            if not fut.cancelled() and fut.exception() is None:
                fut.result().abort()  # an empty folder: removing it does not block the loop
            raise

    async def _write_frames(self, tile: TileWrite) -> None:
        closed = False
        while not closed or self._pending:
            download = await self._arrivals.get()
            if download is None:
                closed = True
                continue
            if isinstance(download, str):  # keep a held frame
                held = self._held.pop(download)
                self._hold.discard(download)
                await _in_thread(self._write, tile, held)
                del held
                continue
            spec = self._pending.pop(download)
            frame = download.result()  # a camera's timeout or failure ends the attempt here
            del download  # the task holds the frame too: let both go once written
            window = self._windows[spec.name]
            if spec.name in self._hold:
                # The fringes wait for these: verify them at once, side by side (one thread
                # each), while the stream goes on; a bad one fails the capture's wait.
                check = asyncio.create_task(self._verify_held(frame, window))
                self._checks.add(check)
                check.add_done_callback(self._checks.discard)
            else:
                await _in_thread(self._verify_and_write, tile, frame, window)
            del frame

    async def _verify_held(self, frame: CapturedFrame, window: ShutterWindow) -> None:
        name = frame.spec.name
        fut = self._verified.get(name)
        try:
            await _in_thread(self._verify, frame, window)
        except Exception as exc:
            if fut is not None and not fut.done():
                fut.set_exception(exc)
                fut.exception()  # retrieved: the capture re-raises it if it still waits
            return
        if self.task.done():
            return  # the attempt is over
        if fut is not None and not fut.done() and self._verified.get(name) is fut:
            self._held[name] = frame
            fut.set_result(frame)

    def _verify(self, frame: CapturedFrame, window: ShutterWindow) -> None:
        name = frame.spec.name
        sink = self._sink
        verify_frame(
            frame,
            shape=sink.shapes[name],
            window=window,
            tolerance=sink.tolerance,
            bits=sink.metas[name].bits,
        )

    def _write(self, tile: TileWrite, frame: CapturedFrame) -> None:
        tile.add(self._sink.meta_for(frame.spec), frame.image)

    def _verify_and_write(
        self, tile: TileWrite, frame: CapturedFrame, window: ShutterWindow
    ) -> None:
        """In a worker thread: hashing and writing a frame must not hold up the event loop."""
        self._verify(frame, window)
        self._write(tile, frame)
