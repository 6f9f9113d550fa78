"""One attempt at one tile: run its steps and hand each download to the tile's stream.

``capture_tile`` drives the device, projector and cameras through the tile's
steps and returns as soon as the last exposure is over, with the downloads
still running. Each download goes to the attempt's ``TileStream``
(edge/scan/frame_stream.py), which verifies and writes every frame as it
arrives and, once all are there (usually while the next tile moves and
exposes), commits the tile atomically, re-reads its checksums and only then
journals it done.
"""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable, Mapping
from dataclasses import dataclass, field

from edge.hardware.interfaces import Camera, CameraTimeout, CapturedFrame, Projector, ShutterWindow
from edge.plan.scan_plan import ScanPlan
from edge.plan.tile_program import (
    Expose,
    GlossSequence,
    Move,
    ProjectorPower,
    gloss_sequence_lines,
)
from edge.scan.errors import TileInterrupted
from edge.scan.frame_stream import TileSink, TileStream
from edge.scan.jsonlog import ScanLog
from edge.scan.lights import LightRecorder, TileEvents, archive_events
from edge.scan.link import DeviceLink
from processing.archive.manifest_builder import utc_now
from processing.archive.models import FirmwareEvent, TileCapture
from processing.archive.tiling import PlannedTile
from processing.virtual_rig.routine import FrameSpec


@dataclass
class Waits:
    """Wall time this attempt spent waiting on hardware, s."""

    device_s: float = 0.0
    camera_s: float = 0.0


@dataclass
class CapturedTile:
    """A tile whose exposures are done; its frames may still be downloading and writing."""

    tile: PlannedTile
    attempt: int
    record: TileCapture
    waits: Waits
    stream: TileStream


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
    #: Per camera: done when its last started download is over (delivered, failed or
    #: cancelled). A future, not the task, so no delivered frame is kept alive by it.
    downloads_over: dict[str, asyncio.Future[None]] = field(default_factory=dict)


async def _timed_camera(waits: Waits, aw: Awaitable[None]) -> None:
    loop = asyncio.get_running_loop()
    t0 = loop.time()
    try:
        await aw
    finally:
        waits.camera_s += loop.time() - t0


async def _download(
    cam: Camera,
    spec: FrameSpec,
    window: ShutterWindow,
    timeout_s: float,
    queued_behind: asyncio.Future[None] | None = None,
) -> CapturedFrame:
    """``cam.download``, at most ``timeout_s`` after the camera's previous frame is over.

    A camera sends its frames one at a time, so at full resolution a frame
    waits tens of seconds behind the ones exposed before it (13 frames, 1.1 GB
    per 3D camera and tile: 55 s at 20 MB/s). Only the camera's own delay
    counts: the clock starts when ``queued_behind`` (the previous download
    of this camera) is over. The download itself starts at once, since the
    readout starts at the shutter.
    """
    loop = asyncio.get_running_loop()
    try:
        async with asyncio.timeout(None) as clock:
            entered = True

            def start_clock(_: object = None) -> None:
                if entered:  # a callback may run after the download is over
                    clock.reschedule(loop.time() + timeout_s)

            if queued_behind is None or queued_behind.done():
                start_clock()
            else:
                queued_behind.add_done_callback(start_clock)
            try:
                return await cam.download(spec, window)
            finally:
                entered = False
                if queued_behind is not None:
                    queued_behind.remove_done_callback(start_clock)
    except TimeoutError:
        raise CameraTimeout(
            f"camera {cam.name}: frame {spec.name} not delivered "
            f"(nothing from the camera for {timeout_s:g} s)"
        ) from None


def _start_download(
    ctx: TileContext, spec: FrameSpec, window: ShutterWindow
) -> asyncio.Task[CapturedFrame]:
    """Start ``spec``'s download, queued behind the camera's previous one (see ``_download``)."""
    loop = asyncio.get_running_loop()
    before = ctx.downloads_over.get(spec.camera)
    over: asyncio.Future[None] = loop.create_future()
    ctx.downloads_over[spec.camera] = over
    cam = ctx.cameras[spec.camera]
    task = asyncio.create_task(
        _download(cam, spec, window, ctx.plan.config.cameras.timeout_s, before)
    )

    def release(_: object) -> None:
        if not over.done():
            over.set_result(None)

    # A done callback, not a finally: it also runs for a task cancelled before it started.
    task.add_done_callback(release)
    return task


async def capture_tile(
    ctx: TileContext, tile: PlannedTile, attempt: int, sink: TileSink
) -> CapturedTile:
    """Run ``tile``'s steps, streaming its frames into ``sink``.

    Raises ``TileFailed`` subclasses or device errors on faults (the attempt's
    stream is then abandoned: nothing of it stays in the archive).
    """
    plan, link = ctx.plan, ctx.link
    waits = Waits()
    device_before = link.waits.device_s
    ctx.events.start()
    ctx.lights.tile_id, ctx.lights.attempt = tile.tile_id, attempt
    stream = TileStream(sink, tile.tile_id, attempt)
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
                    stream.add(f, window, _start_download(ctx, f, window))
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
                    frames_by_window[t0] = [f.name]
                    stream.add(f, window, _start_download(ctx, f, window))
        _check_spoiled(ctx)
    except BaseException:
        await stream.abandon()
        raise
    finally:
        ctx.events.active = False
        waits.device_s += link.waits.device_s - device_before
    try:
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
    except BaseException:
        await stream.abandon()  # an unclosed stream would wait for frames forever
        raise
    stream.close(record)
    return CapturedTile(tile, attempt, record, waits, stream)


def _check_spoiled(ctx: TileContext) -> None:
    if ctx.events.spoiled:
        raise TileInterrupted(ctx.events.spoiled)
