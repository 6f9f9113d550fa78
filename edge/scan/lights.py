"""Firmware notices during a scan: light-on intervals (journaled) and each tile's events.

``LightRecorder`` turns ``ev LIGHT src=<LED|PROJ> level=<n>`` into intervals on
the controller clock and journals each as it opens and closes (an interval open
at a reboot is closed at the light's maximum on-time, an upper bound).
``TileEvents`` keeps the notices of the tile being captured and flags what
means a step did not happen as planned: an unrequested ``HOLD`` (a bit flip can
make a byte into ``!``), a light switched off by ``TIMEOUT``, ``HB``, ``ESTOP``
or ``STOP``, or an alarm.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from edge.device.events import Notice
from edge.journal import Journal, JournalError
from processing.archive.models import FirmwareEvent
from protocol.messages import Alarm, Event

LIGHT_SOURCES = ("LED", "PROJ")
FORCED_OFF = frozenset({"TIMEOUT", "HB", "ESTOP", "STOP", "HOLD"})


@dataclass
class LightRecorder:
    """Journals light-on intervals of the LED panel and the projector."""

    journal: Journal
    max_on_us: dict[str, int]
    boot: int = 0
    stage_mm: tuple[float, float] = (0.0, 0.0)
    tile_id: str | None = None
    attempt: int | None = None
    error: JournalError | None = None
    _open: dict[str, tuple[int, float]] = field(default_factory=dict)

    def __call__(self, notice: Notice) -> None:
        if not isinstance(notice, Event):
            return
        if notice.name == "BOOT":
            self.close_all_estimated()
            return
        if notice.name != "LIGHT":
            return
        src = notice.fields.get("src", "")
        if src not in LIGHT_SOURCES:
            return
        raw = notice.int_field("level") or 0
        level = raw / 255.0 if src == "LED" else float(raw > 0)
        try:
            if src in self._open:
                rid, _ = self._open.pop(src)
                self.journal.light_off(rid, notice.t_us)
            if level > 0:
                rid = self.journal.light_on(
                    src=src,
                    level=level,
                    x_mm=self.stage_mm[0],
                    y_mm=self.stage_mm[1],
                    boot=self.boot,
                    on_us=notice.t_us,
                    tile_id=self.tile_id,
                    attempt=self.attempt,
                )
                self._open[src] = (rid, level)
        except JournalError as exc:
            self.error = exc

    def close_all_estimated(self) -> None:
        """The board restarted with lights on: their off time is unknown, bound it."""
        try:
            self.journal.close_open_lights(self.max_on_us)
        except JournalError as exc:
            self.error = exc
        self._open.clear()

    @property
    def any_on(self) -> bool:
        """A light is on, as far as the events say."""
        return bool(self._open)


@dataclass
class TileEvents:
    """The notices of one tile attempt, and whether something spoiled it."""

    notices: list[Event] = field(default_factory=list)
    spoiled: str | None = None
    unrequested_hold: bool = False
    active: bool = False

    def __call__(self, notice: Notice) -> None:
        if not self.active:
            return
        if isinstance(notice, Alarm):
            self.spoiled = self.spoiled or f"alarm A{notice.code}"
            return
        if not isinstance(notice, Event):
            return
        self.notices.append(notice)
        if notice.name == "HOLD":
            self.unrequested_hold = True
            self.spoiled = self.spoiled or "unrequested HOLD (a real-time byte flipped?)"
        elif notice.name == "LIGHT" and notice.fields.get("why") in FORCED_OFF:
            src, why = notice.fields.get("src"), notice.fields.get("why")
            self.spoiled = self.spoiled or f"light {src} forced off (why={why})"

    def start(self) -> None:
        """A new attempt."""
        self.notices, self.spoiled, self.unrequested_hold, self.active = [], None, False, True

    def shutter_windows(self, since: int, mask: int) -> list[tuple[int, int]]:
        """(t_on, t_off) µs of SHUT events of ``mask`` from notice index ``since`` on."""
        out: list[tuple[int, int]] = []
        t_on: int | None = None
        for n in self.notices[since:]:
            if n.name != "SHUT" or n.int_field("cam") != mask:
                continue
            if n.fields.get("on") == "1":
                t_on = n.t_us
            elif t_on is not None:
                out.append((t_on, n.t_us))
                t_on = None
        return out


def archive_events(
    notices: list[Event], frames_by_window: dict[int, list[str]]
) -> list[FirmwareEvent]:
    """Firmware events for tile.json (ms since boot), with frame names on exposures.

    ``frames_by_window`` maps a SHUT-on time (µs) to the frames that exposure took.
    """
    out: list[FirmwareEvent] = []
    for n in notices:
        t = n.t_us / 1000.0
        if n.name == "LIGHT" and n.fields.get("src") in LIGHT_SOURCES:
            lvl = n.int_field("level") or 0
            kind = ("led" if n.fields["src"] == "LED" else "projector") + ("_on" if lvl else "_off")
            value = lvl / 255.0 if n.fields["src"] == "LED" else float(lvl)
            out.append(FirmwareEvent(kind=kind, t_ms=t, value=value))
        elif n.name == "POL":
            out.append(
                FirmwareEvent(kind="polarizer_at", t_ms=t, value=(n.int_field("a") or 0) / 1000)
            )
        elif n.name == "SHUT":
            on = n.fields.get("on") == "1"
            names = frames_by_window.get(n.t_us, []) if on else []
            if not on:
                # the frames of the exposure this closes: the latest opening before it
                starts = [k for k in frames_by_window if k <= n.t_us]
                names = frames_by_window[max(starts)] if starts else []
            for name in names:
                out.append(
                    FirmwareEvent(
                        kind="exposure_start" if on else "exposure_end", t_ms=t, frame=name
                    )
                )
    out.sort(key=lambda e: e.t_ms)
    return out
