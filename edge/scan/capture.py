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
from dataclasses import dataclass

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


async def capture_tile(
    ctx: TileContext, tile: PlannedTile, attempt: int, sink: TileSink
) -> CapturedTile:
    """Run ``tile``'s steps, streaming its frames into ``sink``.

    Raises ``TileFailed`` subclasses or device errors on faults (the attempt's
    stream is then abandoned: nothing of it stays in the archive).
    """
    plan, link = ctx.plan, ctx.link
    cfg = plan.config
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
                    stream.add(
                        f,
                        window,
                        asyncio.create_task(
                            _download(ctx.cameras[f.camera], f, window, cfg.cameras.timeout_s)
                        ),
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
                    frames_by_window[t0] = [f.name]
                    stream.add(
                        f,
                        window,
                        asyncio.create_task(_download(cam, f, window, cfg.cameras.timeout_s)),
                    )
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
