"""The scan runner: every tile of the plan, exactly once, through faults.

One ``asyncio.run`` (in the CLI) drives this coroutine; resources live in one
``AsyncExitStack``. The loop, per tile: check the operator's wishes, the light
budget and the free disk; journal the attempt; capture it (move, colour,
gloss, meter, fringes at the metered exposure; the budget is checked again
once the meter knows the fringes' light); then let it download, verify and
write while the next tile moves and exposes (one tile in flight). Faults are
handled by kind:

=============================  ===============================================
lost link / no reply           reconnect (same boot expected), retry the tile
board rebooted                 HELLO, configure, home, retry the tile
unrequested HOLD, E12, forced  resume a hold at once (checked by `?`), retry the tile
light-off, A2 heartbeat alarm
camera timeout / bad frame     reset the camera, retry the tile
e-stop, hard limit             stop, pause (exit 3): a person must look
disk full, budget reached      stop, pause (exit 3)
too many attempts at a tile    pause (exit 3)
pause / abort (signal, MQTT)   Ctrl-X (lights off, motors stop), tile retried
=============================  ===============================================

``paintscan scan --resume`` continues from the journal in every case.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import shutil
from collections.abc import Callable, Coroutine, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from edge.device import DeviceAlarm, DeviceError, DeviceRebooted, DeviceRejected
from edge.device.events import Notice
from edge.hardware.interfaces import Camera, CameraFailed, CameraTimeout, Projector
from edge.journal import Journal, JournalError
from edge.plan.scan_plan import ScanPlan
from edge.scan.archive_setup import DOSE_NAME, frame_metas, limits_ms
from edge.scan.budget import check_before_fringes, check_before_tile, dose_now
from edge.scan.capture import CapturedTile, TileContext, capture_tile
from edge.scan.control import ScanControl
from edge.scan.dose import DoseMap, dose_from_lights
from edge.scan.errors import ScanAborted, ScanPaused, TileFailed
from edge.scan.frame_stream import TileSink
from edge.scan.lights import LightRecorder, TileEvents
from edge.scan.link import LINK_ERRORS, DeviceLink
from edge.scan.metering import TileMetering
from edge.scan.reporting import Reporter
from processing.archive.errors import ArchiveError
from processing.archive.tiling import PlannedTile
from processing.archive.writer import ArchiveWriter
from protocol.messages import Event

Outcome = Literal["finished", "paused", "aborted"]


@dataclass
class TileTiming:
    """One tile cycle: wall time and what it waited on, s."""

    tile_id: str
    wall_s: float
    device_s: float
    camera_s: float

    @property
    def overhead_s(self) -> float:
        """Edge overhead: wall time not spent waiting on the device or the cameras."""
        return self.wall_s - self.device_s - self.camera_s


@dataclass
class ScanResult:
    """How the scan ended."""

    outcome: Outcome
    reason: str
    done: int
    total: int
    timings: list[TileTiming] = field(default_factory=list)
    dose: DoseMap | None = None


@dataclass
class Hardware:
    """The parts the runner drives (real or simulated), and the device port."""

    port: str
    cameras: Mapping[str, Camera]
    projector: Projector
    speed: float = 1.0
    set_stage: Callable[[tuple[float, float]], None] | None = None


class ScanRunner:
    """Runs one scan; see the module docstring for the fault policy."""

    def __init__(
        self,
        plan: ScanPlan,
        hardware: Hardware,
        journal: Journal,
        writer: ArchiveWriter,
        *,
        control: ScanControl,
        reporter: Reporter,
    ) -> None:
        self.plan, self.hw, self.journal, self.writer = plan, hardware, journal, writer
        self.control, self.reporter = control, reporter
        cfg = plan.config
        self.log = reporter.log
        self.limits = limits_ms(plan, hardware.speed)
        boot_text = journal.get("boot")
        self.link = DeviceLink(
            hardware.port,
            cfg.device,
            cfg.rig,
            speed=hardware.speed,
            limits_ms=self.limits,
            log=self.log,
            expected_boot=int(boot_text) if boot_text else None,
        )
        max_on = {"LED": self.limits["LED_MAX"] * 1000, "PROJ": self.limits["PROJ_MAX"] * 1000}
        self.lights = LightRecorder(journal, max_on)
        self.events = TileEvents()
        self.link.add_listener(self.lights)
        self.link.add_listener(self.events)
        self.link.add_listener(self._watch_hold)
        self._hold_tasks: set[asyncio.Task[None]] = set()
        self.sink = TileSink(
            writer,
            journal,
            frame_metas(plan),
            plan.shapes,
            tolerance=cfg.capture.exposure_tolerance,
        )
        self.timings: list[TileTiming] = []
        self._inflight: CapturedTile | None = None
        set_stage = hardware.set_stage
        self.ctx = TileContext(
            plan,
            self.link,
            hardware.cameras,
            hardware.projector,
            self.lights,
            self.events,
            self.log,
            journal,
            set_stage=set_stage,
            on_metered=self._metered,
        )

    def _watch_hold(self, notice: Notice) -> None:
        """An ``ev HOLD`` the runner never asked for (a byte flipped into ``!``): resume."""
        if isinstance(notice, Event) and notice.name == "HOLD":
            task = asyncio.get_running_loop().create_task(self._resume_unrequested_hold())
            self._hold_tasks.add(task)
            task.add_done_callback(self._hold_tasks.discard)

    async def _resume_unrequested_hold(self) -> None:
        client = self.link.client
        if client is None:
            return
        try:
            st = await client.status()
            if st.fields.get("state") == "HOLD":
                await client.resume()
                self.log.write("hold_resumed", "warning", why="unrequested HOLD")
        except (DeviceError, *LINK_ERRORS) as exc:
            self.log.write("hold_not_resumed", "warning", error=str(exc))

    # ------------------------------------------------------------ top level

    async def run(self) -> ScanResult:
        """Scan every tile not yet done; return how it ended (never raises for faults)."""
        total = len(self.plan.grid.tiles)
        try:
            n = self.journal.close_open_lights(self.lights.max_on_us)
            if n:
                self.log.write("lights_estimated", "warning", intervals=n)
            self.journal.set_status("running")
            await self._connect()
            outcome, reason = await self._loop()
        except ScanPaused as exc:
            outcome, reason = "paused", str(exc)
        except ScanAborted as exc:
            outcome, reason = "aborted", str(exc)
        except JournalError as exc:
            outcome, reason = "paused", f"journal: {exc}; free space, then run --resume"
        finally:
            await self._make_safe()
        done = sum(t.state == "done" for t in self.journal.tiles())
        if outcome == "finished" and done != total:
            outcome, reason = "paused", f"{total - done} tile(s) not done"
        dose = self._write_dose()
        with contextlib.suppress(JournalError):
            self.journal.set_status(outcome, reason)
        self.log.write(
            "scan_end",
            outcome=outcome,
            reason=reason,
            done=done,
            total=total,
            reconnects=self.link.reconnects,
            reboots=self.link.reboots,
            homes=self.link.homes,
        )
        return ScanResult(outcome, reason, done, total, self.timings, dose)

    async def _connect(self) -> None:
        try:
            await self.link.connect()
        except DeviceAlarm as exc:
            raise ScanPaused(f"device alarm while connecting: {exc}") from None
        except (DeviceError, *LINK_ERRORS) as exc:
            raise ScanPaused(f"device {self.link.port}: cannot prepare the rig ({exc})") from None
        self.lights.boot = self.link.boot or 0
        self.journal.set(boot=str(self.link.boot))

    async def _make_safe(self) -> None:
        st = await self.link.stop_safely()
        if st is not None:
            # Disarm the heartbeat so the idle board does not sit in ALARM A2 after we go.
            with contextlib.suppress(DeviceError, *LINK_ERRORS):
                await self.link.request("HB", "T=0")
        if st is not None:
            self.log.write("rig_safe", state=st.state, led=st.led, proj=st.proj, cam=st.cam)
        else:
            self.log.write("rig_unreachable", "warning")
        await self.link.close()

    def _write_dose(self) -> DoseMap | None:
        cfg = self.plan.config
        try:
            dose = dose_from_lights(self.journal.lights(), cfg.painting, cfg.light)
            self.writer.write_json(DOSE_NAME, dose.to_json())
        except (OSError, JournalError) as exc:
            self.log.write("dose_not_written", "error", error=str(exc))
            return None
        return dose

    # ------------------------------------------------------------ the tile loop

    async def _loop(self) -> tuple[Outcome, str]:
        queue = [self.plan.grid.by_id(t.tile_id) for t in self.journal.tiles() if t.state != "done"]
        done = len(self.plan.grid.tiles) - len(queue)
        self.reporter.start(len(self.plan.grid.tiles), done)
        loop = asyncio.get_running_loop()
        self._inflight = None
        try:
            return await self._tile_loop(queue, loop.time(), loop)
        finally:
            # A pause or abort between tiles still lets the tile in flight finish writing.
            if self._inflight is not None:
                with contextlib.suppress(ScanPaused, ScanAborted):
                    await self._settle(self._inflight)
                self._inflight = None

    async def _tile_loop(
        self, queue: list[PlannedTile], t_cycle: float, loop: asyncio.AbstractEventLoop
    ) -> tuple[Outcome, str]:
        while queue or self._inflight is not None:
            inflight = self._inflight
            captured: CapturedTile | None = None
            if queue:
                await self._checkpoint()
                tile = queue.pop(0)
                self._preflight(tile)
                attempt = self.journal.start_attempt(tile.tile_id)
                self.reporter.tile_started(tile, attempt)
                try:
                    captured = await self._interruptible(
                        capture_tile(self.ctx, tile, attempt, self.sink)
                    )
                except (
                    TileFailed,
                    CameraTimeout,
                    CameraFailed,
                    DeviceRejected,
                    DeviceRebooted,
                    *LINK_ERRORS,
                ) as exc:
                    await self._recover(tile, attempt, exc)
                    queue.insert(0, tile)
            # The previous tile downloaded and wrote while this one moved and exposed (this
            # tile's frames are already streaming to its folder as they download).
            camera_wait = 0.0
            if inflight is not None:
                self._inflight = None
                try:
                    failed, camera_wait = await self._settle(inflight)
                except BaseException:
                    # A pause from the previous tile (disk full, journal, archive): give up
                    # this tile's stream too, or it would write on unowned after the scan
                    # (resume retakes the tile).
                    if captured is not None:
                        await captured.stream.abandon()
                    raise
                if failed is not None:
                    queue.insert(0, failed)
            if captured is not None:
                # One cycle: this tile's capture plus the tail of the previous tile's finish.
                timing = TileTiming(
                    captured.tile.tile_id,
                    wall_s=loop.time() - t_cycle,
                    device_s=captured.waits.device_s,
                    camera_s=captured.waits.camera_s + camera_wait,
                )
                self.timings.append(timing)
                self.log.write(
                    "tile_cycle",
                    tile=timing.tile_id,
                    wall_s=round(timing.wall_s, 5),
                    device_s=round(timing.device_s, 5),
                    camera_s=round(timing.camera_s, 5),
                    overhead_s=round(timing.overhead_s, 5),
                )
                self._inflight = captured
            t_cycle = loop.time()
            if self.lights.error is not None:
                raise ScanPaused(f"journal: {self.lights.error}")
        return "finished", "all tiles captured"

    async def _interruptible(self, coro: Coroutine[Any, Any, CapturedTile]) -> CapturedTile:
        """Run the capture unless a pause or abort comes first (then stop the rig)."""
        task = asyncio.ensure_future(coro)
        stopper = asyncio.ensure_future(self.control.interrupt.wait())
        try:
            await asyncio.wait({task, stopper}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            stopper.cancel()
        if task.done():
            return task.result()
        task.cancel()
        with contextlib.suppress(BaseException):
            await task
        await self.link.stop_safely()
        raise TileFailed(f"interrupted: {self.control.reason}")

    async def _settle(self, captured: CapturedTile) -> tuple[PlannedTile | None, float]:
        """Await the previous tile's stream: (tile to capture again or None, camera wait s)."""
        loop = asyncio.get_running_loop()
        t_wait = loop.time()
        await captured.stream.downloaded.wait()
        camera_wait = loop.time() - t_wait
        tile = captured.tile
        try:
            await captured.stream.task
        except (CameraTimeout, CameraFailed, TileFailed) as exc:
            await self._recover(tile, captured.attempt, exc)
            return tile, camera_wait
        except OSError as exc:
            if exc.errno == errno.ENOSPC:
                raise ScanPaused(
                    f"disk full writing tile {tile.tile_id} in {self.writer.root}: free space, "
                    "then run paintscan scan --resume"
                ) from None
            raise ScanPaused(f"cannot write tile {tile.tile_id}: {exc}") from None
        except JournalError as exc:
            raise ScanPaused(f"journal: {exc}") from None
        except ArchiveError as exc:
            raise ScanPaused(f"archive refused tile {tile.tile_id}: {exc}") from None
        self.log.write("tile_done", tile=tile.tile_id, attempt=captured.attempt)
        self.reporter.tile_done(tile, dose_now(self.plan, self.journal))
        return None, camera_wait

    def _metered(self, tile: PlannedTile, metering: TileMetering) -> None:
        """A tile's metering is known: report it, and stop before its fringes if their
        light would take any area above the budget."""
        self.reporter.tile_metered(tile, metering)
        check_before_fringes(self.plan, self.journal, tile, metering)

    async def _checkpoint(self) -> None:
        """Between tiles: honour abort, wait out a pause."""
        if self.control.aborted:
            raise ScanAborted(f"aborted ({self.control.reason})")
        if self.control.paused:
            self.journal.set_status("paused", self.control.reason)
            self.reporter.paused(self.control.reason)
            await self.control.wait_resumed()
            if self.control.aborted:
                raise ScanAborted(f"aborted ({self.control.reason})")
            self.journal.set_status("running", "resumed")
            self.reporter.resumed()

    def _preflight(self, tile: PlannedTile) -> None:
        cfg = self.plan.config
        free = shutil.disk_usage(self.writer.root).free
        need = cfg.output.reserve_tiles * self.plan.estimate.tile_bytes
        if free < need:
            raise ScanPaused(
                f"disk low in {self.writer.root}: {free / 1e6:.0f} MB free, keeping "
                f"{need / 1e6:.0f} MB for {cfg.output.reserve_tiles} tiles; free space, then "
                "run paintscan scan --resume"
            )
        check_before_tile(self.plan, self.journal, tile)

    async def _recover(self, tile: PlannedTile, attempt: int, exc: BaseException) -> None:
        """Put the tile back, repair what the fault broke, or pause."""
        reason = f"{type(exc).__name__}: {exc}"
        self.log.write(
            "attempt_failed", "warning", tile=tile.tile_id, attempt=attempt, reason=reason
        )
        self.journal.mark_pending(tile.tile_id, reason)
        self.reporter.fault(tile, reason)
        try:
            await self._repair(exc, reason)
        except (DeviceError, *LINK_ERRORS) as again:
            # The repair itself hit the device fault (e.g. a reset during re-homing).
            self.log.write("repair_failed", "warning", reason=str(again))
            try:
                await self.link.reconnect(str(again))
            except (DeviceError, *LINK_ERRORS) as last:
                raise ScanPaused(f"device {self.link.port}: cannot recover ({last})") from None
        self.lights.boot = self.link.boot or 0
        self.journal.set(boot=str(self.link.boot))
        if attempt >= self.plan.config.output.max_attempts and not self.control.stopping:
            raise ScanPaused(
                f"tile {tile.tile_id} failed {attempt} times (last: {reason}); "
                "check the rig, then run paintscan scan --resume"
            )

    async def _repair(self, exc: BaseException, reason: str) -> None:
        """Undo what ``exc`` broke: reset cameras, clear alarms, reconnect, re-home."""
        if isinstance(exc, CameraTimeout | CameraFailed | TileFailed):
            for cam in self.hw.cameras.values():
                await cam.reset()
        if self.control.aborted:
            raise ScanAborted(f"aborted ({self.control.reason})")
        if self.control.paused:
            return
        if isinstance(exc, DeviceAlarm):
            st = await self.link.status_reply()
            await self.link.clear_alarm(st)  # raises ScanPaused for e-stop / hard limit
        elif isinstance(exc, DeviceRebooted):
            await self.link.recover_reboot()
        elif isinstance(exc, LINK_ERRORS):
            await self.link.reconnect(reason)
        elif isinstance(exc, DeviceRejected) and exc.code not in (8, 10, 12):
            raise ScanPaused(f"device refused a request: {exc}") from None
        elif isinstance(exc, DeviceRejected | TileFailed):
            await self._resync()

    async def _resync(self) -> None:
        """After E8/E12/a hold: stop what runs, resume a hold, re-home if needed."""
        st = await self.link.stop_safely()
        if st is None:
            await self.link.reconnect("no status after stop")
            return
        if st.state == "HOLD" and self.link.client is not None:
            await self.link.client.resume()
            self.log.write("hold_resumed", "warning")
        if st.state == "ALARM":
            await self.link.clear_alarm(st)
        if st.homed != "XYP":
            await self.link.home()
