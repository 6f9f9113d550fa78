"""One attempt at one tile: run its steps, start the downloads, then verify and write it.

``capture_tile`` drives the device, projector and cameras through the tile's
steps and returns as soon as the last exposure is over, with the downloads
still running; ``finish_tile`` (run while the next tile moves and exposes)
waits for them, verifies every frame, writes the tile atomically, re-reads its
checksums, and only then journals it done.
"""

from __future__ import annotations

import asyncio
import hashlib
from collections.abc import Awaitable, Callable, Mapping
from dataclasses import dataclass, field

from edge.hardware.interfaces import Camera, CameraTimeout, CapturedFrame, Projector, ShutterWindow
from edge.journal import Journal
from edge.plan.scan_plan import ScanPlan
from edge.plan.tile_program import (
    Expose,
    GlossSequence,
    Move,
    ProjectorPower,
    gloss_sequence_lines,
)
from edge.scan.errors import FrameInvalid, TileInterrupted
from edge.scan.jsonlog import ScanLog
from edge.scan.lights import LightRecorder, TileEvents, archive_events
from edge.scan.link import DeviceLink
from processing.archive.manifest_builder import utc_now
from processing.archive.models import FirmwareEvent, FrameMeta, TileCapture
from processing.archive.tiling import PlannedTile
from processing.archive.writer import ArchiveWriter
from processing.virtual_rig.routine import FrameSpec


@dataclass
class Waits:
    """Wall time this attempt spent waiting on hardware, s."""

    device_s: float = 0.0
    camera_s: float = 0.0


@dataclass
class CapturedTile:
    """A tile whose exposures are done; its frames may still be downloading."""

    tile: PlannedTile
    attempt: int
    downloads: dict[str, asyncio.Task[CapturedFrame]]
    windows: dict[str, ShutterWindow]
    record: TileCapture
    waits: Waits
    downloaded: asyncio.Event = field(default_factory=asyncio.Event)

    def cancel(self) -> None:
        """Abandon the downloads."""
        for t in self.downloads.values():
            t.cancel()


@dataclass
class TileContext:
    """What an attempt needs; shared by every tile of the scan."""

    plan: ScanPlan
    link: DeviceLink
    cameras: Mapping[str, Camera]
    projector: Projector
    lights: LightRecorder
    events: TileEvents
    log: ScanLog
    set_stage: Callable[[tuple[float, float]], None] | None = None
    step: str = ""


async def _timed_camera(waits: Waits, aw: Awaitable[None]) -> None:
    loop = asyncio.get_running_loop()
    t0 = loop.time()
    try:
        await aw
    finally:
        waits.camera_s += loop.time() - t0


async def _download(
    cam: Camera, spec: FrameSpec, window: ShutterWindow, timeout_s: float
) -> CapturedFrame:
    try:
        async with asyncio.timeout(timeout_s):
            return await cam.download(spec, window)
    except TimeoutError:
        raise CameraTimeout(
            f"camera {cam.name}: frame {spec.name} not delivered within {timeout_s:g} s"
        ) from None


async def capture_tile(ctx: TileContext, tile: PlannedTile, attempt: int) -> CapturedTile:
    """Run ``tile``'s steps; raise ``TileFailed`` subclasses or device errors on faults."""
    plan, link = ctx.plan, ctx.link
    cfg = plan.config
    waits = Waits()
    device_before = link.waits.device_s
    ctx.events.start()
    ctx.lights.tile_id, ctx.lights.attempt = tile.tile_id, attempt
    downloads: dict[str, asyncio.Task[CapturedFrame]] = {}
    windows: dict[str, ShutterWindow] = {}
    frames_by_window: dict[int, list[str]] = {}
    start_utc = utc_now()
    reported: tuple[float, float] | None = None
    move_done_ms: float | None = None
    boot = link.boot or 0
    try:
        for step in plan.steps(tile):
            _check_spoiled(ctx)
            if isinstance(step, Move):
                ctx.step = f"{tile.tile_id}: moving"
                reply = await link.request("MOVE", f"X={step.x_um}", f"Y={step.y_um}")
                x, y = reply.int_field("x"), reply.int_field("y")
                reported = (x / 1000.0, y / 1000.0) if x is not None and y is not None else None
                stage = reported or (tile.x_mm, tile.y_mm)
                ctx.lights.stage_mm = stage
                if ctx.set_stage is not None:
                    ctx.set_stage(stage)
                st = await link.realtime_status()
                move_done_ms = st.t_us / 1000.0
            elif isinstance(step, ProjectorPower):
                ctx.step = f"{tile.tile_id}: projector {'on' if step.on else 'off'}"
                await link.request("PROJ", f"ON={int(step.on)}")
            elif isinstance(step, Expose):
                first = step.frames[0]
                ctx.step = f"{tile.tile_id}: {first.kind} {first.name.split('_', 1)[1]}"
                await _timed_camera(waits, ctx.projector.show(first))
                for f in step.frames:
                    await _timed_camera(waits, ctx.cameras[f.camera].arm(f))
                reply = await link.request("SHUT", f"C={step.mask}", f"D={step.duration_ms}")
                _check_spoiled(ctx)
                t0, t1 = reply.int_field("t0"), reply.int_field("t1")
                if t0 is None or t1 is None:
                    raise TileInterrupted(f"SHUT reply without t0/t1: {reply.fields}")
                window = ShutterWindow(boot, t0, t1)
                frames_by_window[t0] = [f.name for f in step.frames]
                for f in step.frames:
                    windows[f.name] = window
                    downloads[f.name] = asyncio.create_task(
                        _download(ctx.cameras[f.camera], f, window, cfg.cameras.timeout_s)
                    )
            elif isinstance(step, GlossSequence):
                ctx.step = f"{tile.tile_id}: gloss sequence"
                await link.request("SEQ", "CLR")
                for args in gloss_sequence_lines(step):
                    await link.request("SEQ", *args)
                cam = ctx.cameras["gloss"]
                await _timed_camera(waits, cam.arm(step.frames[0]))
                since = len(ctx.events.notices)
                await link.request("SEQ", "RUN")
                _check_spoiled(ctx)
                found = ctx.events.shutter_windows(since, 4)
                if len(found) != len(step.frames):
                    raise TileInterrupted(
                        f"gloss sequence gave {len(found)} exposures for {len(step.frames)} frames"
                    )
                for f, (t0, t1) in zip(step.frames, found, strict=True):
                    window = ShutterWindow(boot, t0, t1)
                    windows[f.name] = window
                    frames_by_window[t0] = [f.name]
                    downloads[f.name] = asyncio.create_task(
                        _download(cam, f, window, cfg.cameras.timeout_s)
                    )
        _check_spoiled(ctx)
    except BaseException:
        for task in downloads.values():
            task.cancel()
        raise
    finally:
        ctx.events.active = False
        waits.device_s += link.waits.device_s - device_before
    events = list(archive_events(ctx.events.notices, frames_by_window))
    if move_done_ms is not None:
        events.insert(0, FirmwareEvent(kind="move_done", t_ms=move_done_ms))
        events.sort(key=lambda e: e.t_ms)
    record = TileCapture(
        stage_commanded_mm=(tile.x_mm, tile.y_mm),
        stage_reported_mm=reported,
        capture_start_utc=start_utc,
        capture_end_utc=utc_now(),
        events=tuple(events),
        attempt=attempt,
    )
    return CapturedTile(tile, attempt, downloads, windows, record, waits)


def _check_spoiled(ctx: TileContext) -> None:
    if ctx.events.spoiled:
        raise TileInterrupted(ctx.events.spoiled)


def verify_frame(
    frame: CapturedFrame,
    *,
    shape: tuple[int, ...],
    window: ShutterWindow,
    tolerance: float,
    bits: int = 14,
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
    digest = hashlib.sha256(img.tobytes()).hexdigest()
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


async def finish_tile(
    captured: CapturedTile,
    *,
    plan: ScanPlan,
    writer: ArchiveWriter,
    journal: Journal,
    metas: Mapping[str, FrameMeta],
) -> float:
    """Wait for the downloads, verify, write, re-verify on disk, journal done.

    Returns the wall time spent waiting for the downloads (camera time).
    """
    loop = asyncio.get_running_loop()
    t0 = loop.time()
    try:
        frames = {name: await task for name, task in captured.downloads.items()}
    finally:
        captured.downloaded.set()
    camera_s = loop.time() - t0
    tol = plan.config.capture.exposure_tolerance
    for spec in plan.routine:
        if spec.name not in frames:
            raise FrameInvalid(f"frame {spec.name}: never exposed")
        verify_frame(
            frames[spec.name],
            shape=plan.shapes[spec.name],
            window=captured.windows[spec.name],
            tolerance=tol,
        )
    tile_id = captured.tile.tile_id
    pairs = [(metas[s.name], frames[s.name].image) for s in plan.routine]
    await asyncio.to_thread(writer.write_tile, tile_id, pairs, captured.record)
    ok = await asyncio.to_thread(writer.tile_done, tile_id, verify_checksums=True)
    if not ok:
        raise FrameInvalid(f"tile {tile_id}: written but fails its on-disk checksums")
    journal.mark_done(tile_id, attempt=captured.attempt)
    return camera_s
