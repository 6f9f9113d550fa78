"""One attempt at one tile: run its steps and hand each download to the tile's stream.

``capture_tile`` drives the device, projector and cameras through the tile's
steps and returns as soon as the last exposure is over, with the downloads
still running. Each download goes to the attempt's ``TileStream``
(edge/scan/frame_stream.py), which verifies and writes every frame as it
arrives and, once all are there (usually while the next tile moves and
exposes), commits the tile atomically, re-reads its checksums and only then
journals it done.

A metered tile's colour frames are held by the stream (verified, not yet
written) until the ``Meter`` step has metered them (edge/scan/metering.py);
its fringe exposures then take the metered time, and bracket sets only when
the meter asks for them. The meter's masks (the pixels that image the painting)
are built in a thread from the move's reported position onwards.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Awaitable, Callable, Mapping
from dataclasses import dataclass, field

from edge.hardware.interfaces import Camera, CameraTimeout, CapturedFrame, Projector, ShutterWindow
from edge.journal import Journal
from edge.plan.scan_plan import ScanPlan, painting_rect
from edge.plan.tile_program import (
    Expose,
    GlossSequence,
    Meter,
    Move,
    ProjectorPower,
    at_exposure,
    exposed_at,
    gloss_sequence_lines,
)
from edge.scan.errors import TileInterrupted
from edge.scan.frame_stream import TileSink, TileStream
from edge.scan.jsonlog import ScanLog
from edge.scan.lights import LightRecorder, TileEvents, archive_events
from edge.scan.link import DeviceLink
from edge.scan.metering import METERED, TileMetering, journaled_metering, meter_tile
from processing.archive.manifest_builder import utc_now
from processing.archive.models import FirmwareEvent, FringeExposureRecord, TileCapture
from processing.archive.tiling import PlannedTile
from processing.meter_mask import BoolMask, NoPaintingInViewError, policy_meter_masks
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
    metering: TileMetering | None = None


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
    journal: Journal
    set_stage: Callable[[tuple[float, float]], None] | None = None
    #: Told each tile's metering as soon as it is known (the fleet status shows it).
    on_metered: Callable[[PlannedTile, TileMetering], None] | None = None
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
    link = ctx.link
    waits = Waits()
    device_before = link.waits.device_s
    ctx.events.start()
    ctx.lights.tile_id, ctx.lights.attempt = tile.tile_id, attempt
    run = _Attempt(ctx, tile, attempt, TileStream(sink, tile.tile_id, attempt), waits)
    start_utc = utc_now()
    try:
        for step in ctx.plan.steps(tile):
            _check_spoiled(ctx)
            if isinstance(step, Move):
                await run.move(step)
            elif isinstance(step, ProjectorPower):
                ctx.step = f"{tile.tile_id}: projector {'on' if step.on else 'off'}"
                await link.request("PROJ", f"ON={int(step.on)}")
            elif isinstance(step, Expose):
                await run.expose(step)
            elif isinstance(step, Meter):
                await run.meter(step)
            elif isinstance(step, GlossSequence):
                await run.gloss(step)
        _check_spoiled(ctx)
    except BaseException:
        await run.stream.abandon()
        raise
    finally:
        ctx.events.active = False
        waits.device_s += link.waits.device_s - device_before
    try:
        events = list(archive_events(ctx.events.notices, run.frames_by_window))
        if run.move_done_ms is not None:
            events.insert(0, FirmwareEvent(kind="move_done", t_ms=run.move_done_ms))
            events.sort(key=lambda e: e.t_ms)
        m = run.metering
        record = TileCapture(
            stage_commanded_mm=(tile.x_mm, tile.y_mm),
            stage_reported_mm=run.reported,
            capture_start_utc=start_utc,
            capture_end_utc=utc_now(),
            events=tuple(events),
            attempt=attempt,
            fringe_exposure=None
            if m is None
            else FringeExposureRecord.model_validate(m.exposure.record()),
        )
    except BaseException:
        await run.stream.abandon()  # an unclosed stream would wait for frames forever
        raise
    run.stream.close(record)
    return CapturedTile(tile, attempt, record, waits, run.stream, run.metering)


class _Attempt:
    """The state of one attempt at one tile while its steps run."""

    def __init__(
        self, ctx: TileContext, tile: PlannedTile, attempt: int, stream: TileStream, waits: Waits
    ) -> None:
        self.ctx = ctx
        self.tile = tile
        self.attempt = attempt
        self.stream = stream
        self.waits = waits
        self.boot = ctx.link.boot or 0
        self.frames_by_window: dict[int, list[str]] = {}
        self.reported: tuple[float, float] | None = None
        self.move_done_ms: float | None = None
        self.metering: TileMetering | None = None
        # A metered tile: its colour frames are held for the meter; a tile metered by an
        # earlier attempt keeps that metering (and the colour exposure it settled on).
        self.metered = ctx.plan.policy is not None
        self.prior = journaled_metering(ctx.journal, tile.tile_id) if self.metered else None
        self.color: Expose | None = None
        self.color_downloads: list[asyncio.Task[CapturedFrame]] = []
        self.masks: asyncio.Task[tuple[BoolMask, ...] | None] | None = None

    async def move(self, step: Move) -> None:
        ctx = self.ctx
        ctx.step = f"{self.tile.tile_id}: moving"
        reply = await ctx.link.request("MOVE", f"X={step.x_um}", f"Y={step.y_um}")
        x, y = reply.int_field("x"), reply.int_field("y")
        self.reported = (x / 1000.0, y / 1000.0) if x is not None and y is not None else None
        stage = self.reported or (self.tile.x_mm, self.tile.y_mm)
        ctx.lights.stage_mm = stage
        if ctx.set_stage is not None:
            ctx.set_stage(stage)
        policy = ctx.plan.policy
        if self.metered and self.prior is None and policy is not None:
            # The painting's masks are built in a thread while the colour frames expose
            # and download (a fraction of a second at full resolution, off the path).
            rect = painting_rect(ctx.plan.config)
            self.masks = asyncio.create_task(
                asyncio.to_thread(policy_meter_masks, ctx.plan.rig, stage, rect, policy)
            )
            self.masks.add_done_callback(_retrieved)
        st = await ctx.link.realtime_status()
        self.move_done_ms = st.t_us / 1000.0

    async def expose(self, step: Expose) -> None:
        """One stereo exposure; a metered tile's fringes at its metered exposure."""
        hold = False
        if self.metered and step.frames[0].kind == "color":
            if self.prior is not None:
                step = at_exposure(step, self.prior.color_s)
            self.color, hold = step, True
        elif step.exposure == "metered":
            m = self.metering
            if m is None:
                raise TileInterrupted("a metered fringe exposure before the Meter step")
            if step.bracket is not None and not _has(m.exposure.brackets, step.bracket):
                return  # the meter found the tile bright enough: no bracket set
            step = exposed_at(step, m.exposure.base_s)
        ctx = self.ctx
        first = step.frames[0]
        ctx.step = f"{self.tile.tile_id}: {first.kind} {first.name.split('_', 1)[1]}"
        await _timed_camera(self.waits, ctx.projector.show(first))
        for f in step.frames:
            await _timed_camera(self.waits, ctx.cameras[f.camera].arm(f))
        reply = await ctx.link.request("SHUT", f"C={step.mask}", f"D={step.duration_ms}")
        _check_spoiled(ctx)
        t0, t1 = reply.int_field("t0"), reply.int_field("t1")
        if t0 is None or t1 is None:
            raise TileInterrupted(f"SHUT reply without t0/t1: {reply.fields}")
        window = ShutterWindow(self.boot, t0, t1)
        self.frames_by_window[t0] = [f.name for f in step.frames]
        for f in step.frames:
            task = _start_download(ctx, f, window)
            self.stream.add(f, window, task, hold=hold)
            if hold:
                self.color_downloads.append(task)

    async def gloss(self, step: GlossSequence) -> None:
        ctx, link = self.ctx, self.ctx.link
        ctx.step = f"{self.tile.tile_id}: gloss sequence"
        await link.request("SEQ", "CLR")
        for args in gloss_sequence_lines(step):
            await link.request("SEQ", *args)
        cam = ctx.cameras["gloss"]
        await _timed_camera(self.waits, cam.arm(step.frames[0]))
        since = len(ctx.events.notices)
        await link.request("SEQ", "RUN")
        _check_spoiled(ctx)
        found = ctx.events.shutter_windows(since, 4)
        if len(found) != len(step.frames):
            raise TileInterrupted(
                f"gloss sequence gave {len(found)} exposures for {len(step.frames)} frames"
            )
        for f, (t0, t1) in zip(step.frames, found, strict=True):
            window = ShutterWindow(self.boot, t0, t1)
            self.frames_by_window[t0] = [f.name]
            self.stream.add(f, window, _start_download(ctx, f, window))

    async def _color_frames(self) -> list[CapturedFrame]:
        """The held colour frames, once downloaded (camera time) and verified (edge time)."""
        await _timed_camera(self.waits, _all_over(self.color_downloads))
        self.color_downloads = []
        _check_spoiled(self.ctx)
        assert self.color is not None
        return [await self.stream.verified(f.name) for f in self.color.frames]

    async def _retake_color(self, seconds: float) -> list[CapturedFrame]:
        """The colour frames again, ``seconds`` long (the first ones were clipped)."""
        assert self.color is not None
        for f in self.color.frames:
            self.stream.discard(f.name)
        await self.ctx.link.request("PROJ", "ON=1")
        await self.expose(at_exposure(self.color, seconds))
        await self.ctx.link.request("PROJ", "ON=0")
        return await self._color_frames()

    async def meter(self, step: Meter) -> None:
        """Meter the fringe exposure from the colour frames (or keep the journaled one)."""
        ctx, tile = self.ctx, self.tile
        ctx.step = f"{tile.tile_id}: metering"
        plan, policy = ctx.plan, ctx.plan.policy
        assert policy is not None and self.color is not None
        frames = await self._color_frames()
        if self.prior is not None:
            metering = self.prior
        else:
            masks = None
            if self.masks is not None:
                try:
                    masks = await self.masks
                except NoPaintingInViewError as exc:  # the plan checked it at the commanded xy
                    raise TileInterrupted(f"metering: {exc}") from None
                self.masks = None  # the task holds the masks (2 x 37 MB at full resolution)
            metering = await meter_tile(
                frames,
                color_s=self.color.frames[0].exposure_s,
                capture=plan.config.capture,
                policy=policy,
                sensor=plan.rig.sensor,
                attempt=self.attempt,
                retake=self._retake_color,
                masks=masks,
            )
            del masks
        del frames
        planned = plan.config.capture.brackets
        extra = [b for b in metering.exposure.brackets if not _has(planned, b)]
        if extra:
            raise TileInterrupted(f"metering asked for bracket x{extra[0]:g}, not in the plan")
        for f in step.frames:
            self.stream.keep(f.name)
        self.metering = metering
        record = metering.record()
        ctx.journal.log(METERED, tile.tile_id, attempt=self.attempt, **record)
        ctx.log.write(
            "tile_metered",
            "info",
            tile=tile.tile_id,
            attempt=self.attempt,
            meter_s=round(metering.meter_s, 5),
            **record,
        )
        if ctx.on_metered is not None:
            ctx.on_metered(tile, metering)


def _retrieved(task: asyncio.Task[tuple[BoolMask, ...] | None]) -> None:
    """Retrieve an abandoned attempt's mask error, so asyncio does not log it."""
    if not task.cancelled():
        task.exception()


def _has(values: tuple[float, ...], x: float) -> bool:
    return any(math.isclose(v, x, rel_tol=1e-9) for v in values)


async def _all_over(tasks: list[asyncio.Task[CapturedFrame]]) -> None:
    if tasks:
        await asyncio.wait(tasks)


def _check_spoiled(ctx: TileContext) -> None:
    if ctx.events.spoiled:
        raise TileInterrupted(ctx.events.spoiled)
