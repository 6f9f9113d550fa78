"""The fleet view behind ``paintscan monitor``: every rig's latest status as a table.

:class:`FleetView` folds messages from ``paintscan/#`` into one row per rig; it is pure
(no I/O, the caller passes the current time), so it is tested without a terminal.
Heartbeat age is computed from the rig's own timestamp, so rig and monitor clocks
should be NTP-synchronised; a rig is *stale* when its heartbeat is older than
``stale_factor`` × its announced interval.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime, timedelta

from rich.table import Table
from rich.text import Text

from edge.mqtt.errors import FleetMqttError
from edge.mqtt.messages import Heartbeat, RigEvent, RigState, RigStatus, parse_model
from edge.mqtt.topics import AVAILABLE, NOT_AVAILABLE, Leaf, parse_rig_topic

_STATE_STYLE = {
    RigState.IDLE: "cyan",
    RigState.HOMING: "yellow",
    RigState.SCANNING: "green",
    RigState.PAUSED: "yellow",
    RigState.ALARM: "bold red",
    RigState.OFFLINE: "dim red",
}


@dataclass
class RigRow:
    """What the monitor knows about one rig."""

    site: str
    rig: str
    status: RigStatus | None = None
    available: bool | None = None
    heartbeat: Heartbeat | None = None
    last_event: RigEvent | None = None

    def effective_state(self) -> RigState | None:
        """The snapshot's state, overridden by ``offline`` availability (the will)."""
        if self.available is False:
            return RigState.OFFLINE
        return self.status.state if self.status is not None else None

    def heartbeat_age(self, now: datetime) -> timedelta | None:
        """Time since the rig's last heartbeat, by the rig's timestamp."""
        return None if self.heartbeat is None else now - self.heartbeat.at

    def is_stale(self, now: datetime, stale_factor: float) -> bool:
        """Whether the heartbeat is missing or older than ``stale_factor`` intervals."""
        age = self.heartbeat_age(now)
        if age is None or self.heartbeat is None:
            return True
        return age.total_seconds() > stale_factor * self.heartbeat.interval_s


class FleetView:
    """Latest state of every rig seen on ``paintscan/#``."""

    def __init__(self) -> None:
        self.rows: dict[tuple[str, str], RigRow] = {}
        self.ignored = 0

    def apply(self, topic: str, payload: bytes) -> bool:
        """Fold one message in; return ``False`` (and count it) if it was not usable."""
        try:
            topics, leaf = parse_rig_topic(topic)
            row = self.rows.setdefault((topics.site, topics.rig), RigRow(topics.site, topics.rig))
            if leaf is Leaf.STATE:
                row.status = parse_model(RigStatus, payload)
            elif leaf is Leaf.HEARTBEAT:
                row.heartbeat = parse_model(Heartbeat, payload)
            elif leaf is Leaf.EVENT:
                row.last_event = parse_model(RigEvent, payload)
            elif leaf is Leaf.AVAILABILITY:
                text = payload.decode(errors="replace").strip()
                if text not in (AVAILABLE, NOT_AVAILABLE):
                    self.ignored += 1
                    return False
                row.available = text == AVAILABLE
        except FleetMqttError:
            self.ignored += 1
            return False
        return True

    def table(self, now: datetime, *, stale_factor: float = 3.0) -> Table:
        """Render every rig, sorted by site and rig, as a rich table."""
        table = Table(title="paintscan fleet", expand=False)
        for name, justify in (
            ("site", "left"),
            ("rig", "left"),
            ("state", "left"),
            ("painting", "left"),
            ("tile", "right"),
            ("ETA", "right"),
            ("dose lx·h", "right"),
            ("LED/proj s", "right"),
            ("last error", "left"),
            ("heartbeat", "right"),
        ):
            table.add_column(name, justify=justify)  # type: ignore[arg-type]
        for key in sorted(self.rows):
            table.add_row(*_cells(self.rows[key], now, stale_factor))
        return table


def _duration(delta: timedelta) -> str:
    seconds = int(delta.total_seconds())
    sign = "-" if seconds < 0 else ""
    seconds = abs(seconds)
    hours, rest = divmod(seconds, 3600)
    minutes, secs = divmod(rest, 60)
    if hours:
        return f"{sign}{hours}h{minutes:02d}m"
    if minutes:
        return f"{sign}{minutes}m{secs:02d}s"
    return f"{sign}{secs}s"


def _cells(row: RigRow, now: datetime, stale_factor: float) -> list[Text | str]:
    state = row.effective_state()
    state_cell = (
        Text(state.value, style=_STATE_STYLE[state]) if state is not None else Text("?", "dim")
    )
    status = row.status
    painting = tile = eta = dose = on_time = error = ""
    if status is not None:
        painting = status.painting or ""
        if status.tile_index is not None or status.tiles_total is not None:
            tile = f"{status.tile_index or 0}/{status.tiles_total or '?'}"
        if status.eta is not None:
            eta = f"in {_duration(status.eta - now)}"
        dose = f"{status.light_dose.lux_hours:.2f}"
        on_time = f"{status.light_dose.led_on_s:.0f}/{status.light_dose.projector_on_s:.0f}"
        if status.last_error is not None:
            error = f"{status.last_error.code}: {status.last_error.message}"[:60]
    age = row.heartbeat_age(now)
    age_text = "never" if age is None else _duration(age)
    stale = row.is_stale(now, stale_factor)
    heartbeat = Text(f"{age_text} STALE" if stale else age_text, "bold red" if stale else "green")
    return [row.site, row.rig, state_cell, painting, tile, eta, dose, on_time, error, heartbeat]
