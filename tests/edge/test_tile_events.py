"""The rules for notices during a tile: what spoils a step, and the archive's event list."""

from __future__ import annotations

from edge.scan.lights import TileEvents, archive_events
from protocol.messages import Alarm, Event


def _ev(seq: int, t: int, name: str, **fields: str) -> Event:
    return Event(seq=seq, t_us=t, name=name, fields=fields)


def test_an_unrequested_hold_spoils_the_step() -> None:
    te = TileEvents()
    te.start()
    te(_ev(1, 10, "LIGHT", src="PROJ", level="1", why="CMD"))
    assert te.spoiled is None
    te(_ev(2, 20, "HOLD"))
    assert te.unrequested_hold and te.spoiled is not None and "HOLD" in te.spoiled


def test_a_light_switched_off_by_the_firmware_spoils_the_step() -> None:
    te = TileEvents()
    te.start()
    te(_ev(1, 10, "LIGHT", src="PROJ", level="0", why="TIMEOUT"))
    assert te.spoiled == "light PROJ forced off (why=TIMEOUT)"
    te.start()
    te(Alarm(seq=2, t_us=30, code=1))
    assert te.spoiled == "alarm A1"


def test_notices_outside_a_tile_are_ignored() -> None:
    te = TileEvents()
    te(_ev(1, 10, "HOLD"))
    assert te.spoiled is None and te.notices == []


def test_shutter_windows_and_archive_events_name_the_frames() -> None:
    te = TileEvents()
    te.start()
    for n in (
        _ev(1, 100, "SHUT", cam="4", on="1"),
        _ev(2, 200, "SHUT", cam="4", on="0"),
        _ev(3, 300, "POL", a="90000"),
        _ev(4, 300, "LIGHT", src="LED", level="255", why="SEQ"),
        _ev(5, 400, "SHUT", cam="4", on="1"),
        _ev(6, 500, "SHUT", cam="4", on="0"),
        _ev(7, 500, "LIGHT", src="LED", level="0", why="SEQ"),
    ):
        te(n)
    assert te.shutter_windows(0, 4) == [(100, 200), (400, 500)]
    assert te.shutter_windows(0, 3) == []
    ev = archive_events(te.notices, {100: ["gloss_pol0"], 400: ["gloss_pol90"]})
    kinds = [(e.kind, e.frame, e.value) for e in ev]
    assert kinds == [
        ("exposure_start", "gloss_pol0", None),
        ("exposure_end", "gloss_pol0", None),
        ("polarizer_at", None, 90.0),
        ("led_on", None, 1.0),
        ("exposure_start", "gloss_pol90", None),
        ("exposure_end", "gloss_pol90", None),
        ("led_off", None, 0.0),
    ]
