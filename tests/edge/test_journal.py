"""The journal: durable settings, attempts, reconciliation rules, light intervals."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest

from edge.journal import Journal, JournalError


def test_journal_is_wal_with_full_sync_and_survives_reopening(tmp_path: Path) -> None:
    path = tmp_path / "j.sqlite"
    with Journal(path) as j:
        assert j._db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        assert j._db.execute("PRAGMA synchronous").fetchone()[0] == 2  # FULL
        j.initialise(scan_id="s1", config_digest="d", tiles=["r00_c00", "r00_c01"])
        assert j.start_attempt("r00_c00") == 1
    # Another connection (as after kill -9) sees the committed state.
    db = sqlite3.connect(path)
    assert db.execute("SELECT state, attempts FROM tiles WHERE tile_id='r00_c00'").fetchone() == (
        "capturing",
        1,
    )
    with Journal(path) as j:
        assert j.start_attempt("r00_c00") == 2
        j.mark_done("r00_c00", attempt=2)
        with pytest.raises(JournalError, match="already done"):
            j.start_attempt("r00_c00")
        j.mark_pending("r00_c00", "late failure")  # never undoes a done tile
        assert [t.state for t in j.tiles()] == ["done", "pending"]
        with pytest.raises(JournalError, match="already holds scan s1"):
            j.initialise(scan_id="s2", config_digest="d", tiles=[])


def test_lights_left_open_by_a_crash_are_closed_at_their_maximum(tmp_path: Path) -> None:
    with Journal(tmp_path / "j.sqlite") as j:
        j.initialise(scan_id="s", config_digest="d", tiles=["r00_c00"])
        a = j.light_on(
            src="LED", level=1.0, x_mm=1, y_mm=2, boot=3, on_us=1000, tile_id="r00_c00", attempt=1
        )
        j.light_off(a, 5000)
        j.light_on(
            src="PROJ", level=1.0, x_mm=1, y_mm=2, boot=3, on_us=9000, tile_id="r00_c00", attempt=1
        )
        assert j.close_open_lights({"PROJ": 120_000_000}) == 1
        rows = j.lights()
        assert [(r.src, r.on_us, r.off_us, r.estimated) for r in rows] == [
            ("LED", 1000, 5000, False),
            ("PROJ", 9000, 120_009_000, True),
        ]
