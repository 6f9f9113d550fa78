"""What the operator and the fleet see: a rich progress bar, JSON-lines logs, MQTT status.

The progress bar shows the tile count, the ETA (mean tile cycle so far times the
tiles left) and the current step. MQTT is optional: with ``[mqtt]`` in the config
the ``FleetPublisher`` gets the state, tile index, ETA and light dose after each
tile, and the scan's events.
"""

from __future__ import annotations

import asyncio
import time
from datetime import UTC, datetime, timedelta
from typing import Protocol

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TaskID, TextColumn

from edge.mqtt.messages import ErrorInfo, EventKind, FringeExposureInfo, LightDose, RigState
from edge.mqtt.publisher import FleetPublisher
from edge.scan.dose import DoseMap
from edge.scan.jsonlog import ScanLog
from edge.scan.metering import TileMetering
from processing.archive.tiling import PlannedTile


class Reporter:
    """Fans the runner's progress out to the terminal, the log and the fleet."""

    def __init__(
        self,
        log: ScanLog,
        *,
        console: Console | None,
        fleet: FleetPublisher | None,
        painting: str,
    ) -> None:
        self.log, self.fleet, self.painting = log, fleet, painting
        self._progress: Progress | None = None
        if console is not None:
            self._progress = Progress(
                TextColumn("[bold]{task.fields[step]:<34}"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("tiles  ETA {task.fields[eta]}"),
                console=console,
                transient=False,
            )
        self._task: TaskID | None = None
        self.total = 0
        self.done = 0
        self._cycles: list[float] = []
        self.step = ""
        self._started = time.monotonic()
        self._last_done: float | None = None

    def start(self, total: int, done: int) -> None:
        """The scan (re)starts with ``done`` of ``total`` tiles already captured."""
        self.total, self.done = total, done
        self.log.write("scan_start", total=total, done=done)
        if self._progress is not None and self._task is None:
            self._progress.start()
            self._task = self._progress.add_task(
                "scan", total=total, completed=done, step="starting", eta="?"
            )
        if self.fleet is not None:
            self.fleet.update_state(
                state=RigState.SCANNING,
                painting=self.painting,
                tiles_total=total,
                tile_index=max(1, done),
            )
            self.fleet.event(EventKind.SCAN_STARTED, detail=f"{done}/{total} tiles done")

    def eta(self) -> datetime | None:
        """Expected finish, from the mean tile cycle so far."""
        if not self._cycles:
            return None
        left = self.total - self.done
        return datetime.now(UTC) + timedelta(seconds=left * sum(self._cycles) / len(self._cycles))

    def tile_started(self, tile: PlannedTile, attempt: int) -> None:
        """A tile attempt begins."""
        self.log.write("tile_start", tile=tile.tile_id, attempt=attempt)

    def tile_metered(self, tile: PlannedTile, metering: TileMetering) -> None:
        """A tile's fringe exposure is known: the fleet status shows it."""
        if self.fleet is not None:
            fe = metering.exposure
            self.fleet.update_state(
                fringe_exposure=FringeExposureInfo(
                    tile_id=tile.tile_id,
                    base_s=fe.base_s,
                    brackets=fe.brackets,
                    metered_fraction=fe.metered_fraction,
                    metered_share=fe.metered_share,
                )
            )

    def tile_done(self, tile: PlannedTile, dose: DoseMap) -> None:
        """A tile is in the archive and journaled done."""
        now = time.monotonic()
        wall_s = now - (self._last_done or self._started)
        self._last_done = now
        self.done += 1
        self._cycles.append(wall_s)
        eta = self.eta()
        if self._progress is not None and self._task is not None:
            self._progress.update(
                self._task,
                completed=self.done,
                eta="?" if eta is None else eta.astimezone().strftime("%H:%M:%S"),
            )
        if self.fleet is not None:
            self.fleet.update_state(
                tile_index=min(self.total, self.done),
                eta=eta,
                light_dose=LightDose(
                    lux_hours=dose.max_lux_h,
                    led_on_s=dose.on_s["LED"],
                    projector_on_s=dose.on_s["PROJ"],
                ),
            )
            self.fleet.event(
                EventKind.TILE_DONE, tile_index=self.done, data={"seconds": round(wall_s, 3)}
            )

    def fault(self, tile: PlannedTile, reason: str) -> None:
        """An attempt failed; it will be retried or the scan pauses."""
        if self.fleet is not None:
            self.fleet.update_state(
                last_error=ErrorInfo(code="tile_failed", message=reason[:500], at=datetime.now(UTC))
            )
            self.fleet.event(EventKind.FAULT_RECOVERED, detail=f"{tile.tile_id}: {reason}"[:500])

    def paused(self, reason: str) -> None:
        """Waiting for resume."""
        self.log.write("paused", reason=reason)
        self.step = "paused"
        if self.fleet is not None:
            self.fleet.update_state(state=RigState.PAUSED)

    def resumed(self) -> None:
        """Scanning again."""
        self.log.write("resumed")
        if self.fleet is not None:
            self.fleet.update_state(state=RigState.SCANNING)

    def finished(self, outcome: str, reason: str) -> None:
        """The scan ended."""
        if self.fleet is not None:
            kind = {
                "finished": EventKind.SCAN_FINISHED,
                "aborted": EventKind.SCAN_ABORTED,
            }.get(outcome, EventKind.ALARM)
            self.fleet.update_state(state=RigState.IDLE if outcome != "paused" else RigState.PAUSED)
            self.fleet.event(kind, detail=reason[:500])

    async def tick(self, current: StepSource) -> None:
        """Show the runner's current step on the bar until cancelled."""
        while True:
            if self._progress is not None and self._task is not None:
                self._progress.update(self._task, step=(self.step or current.step)[:34])
            await asyncio.sleep(0.2)

    def close(self) -> None:
        """Stop the bar."""
        if self._progress is not None:
            self._progress.stop()


class StepSource(Protocol):
    """Anything with a ``step`` text (the runner's tile context)."""

    step: str
