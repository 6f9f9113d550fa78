"""The scan journal: a durable SQLite record of every state change of a scan.

Every change is committed (WAL, ``synchronous=FULL``: on disk when ``commit``
returns) *before* the runner acts on it, so after ``kill -9`` or a power loss
``paintscan scan --resume`` knows exactly what had started and what was done.
A tile is ``done`` only once the archive holds it complete and verified; a
tile that was ``capturing`` when the process died is captured again (a new
attempt). Light-on intervals are journaled as they open and close, so the dose
of an interrupted attempt is never lost: an interval left open by a crash is
closed at the firmware's maximum on-time for that light (an upper bound).
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Literal

TileState = Literal["pending", "capturing", "done"]
ScanStatus = Literal["new", "running", "paused", "aborted", "finished"]

SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS tiles (
    tile_id TEXT PRIMARY KEY,
    idx INTEGER NOT NULL UNIQUE,
    state TEXT NOT NULL CHECK (state IN ('pending', 'capturing', 'done')),
    attempts INTEGER NOT NULL DEFAULT 0,
    updated TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS log (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    at TEXT NOT NULL,
    kind TEXT NOT NULL,
    tile_id TEXT,
    data TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS light (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    tile_id TEXT,
    attempt INTEGER,
    src TEXT NOT NULL,
    level REAL NOT NULL,
    x_mm REAL NOT NULL,
    y_mm REAL NOT NULL,
    boot INTEGER NOT NULL,
    on_us INTEGER NOT NULL,
    off_us INTEGER,
    estimated INTEGER NOT NULL DEFAULT 0
);
"""


class JournalError(Exception):
    """The journal cannot be used (corrupt, belongs to another scan, disk full)."""


@dataclass(frozen=True)
class TileRow:
    """One tile's journaled state."""

    tile_id: str
    index: int
    state: TileState
    attempts: int


@dataclass(frozen=True)
class LightRow:
    """One light-on interval on the firmware clock of boot ``boot`` (µs)."""

    src: str
    level: float
    x_mm: float
    y_mm: float
    boot: int
    on_us: int
    off_us: int | None
    estimated: bool
    tile_id: str | None


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


class Journal:
    """The journal of one scan, in ``path`` (SQLite, WAL, synchronous=FULL)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            self._db = sqlite3.connect(path, isolation_level=None, timeout=10.0)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=FULL")
            self._db.executescript(SCHEMA)
        except sqlite3.Error as exc:
            raise JournalError(f"{path}: cannot open the journal: {exc}") from None

    def close(self) -> None:
        """Close the database (everything is already committed)."""
        self._db.close()

    def __enter__(self) -> Journal:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @contextmanager
    def _tx(self) -> Iterator[sqlite3.Connection]:
        try:
            self._db.execute("BEGIN IMMEDIATE")
            try:
                yield self._db
            except BaseException:
                self._db.execute("ROLLBACK")
                raise
            self._db.execute("COMMIT")
        except sqlite3.OperationalError as exc:
            if "full" in str(exc):
                raise JournalError(f"{self.path}: disk full: {exc}") from exc
            raise JournalError(f"{self.path}: {exc}") from exc

    # ------------------------------------------------------------ meta and status

    def get(self, key: str) -> str | None:
        """A meta value, or None."""
        row = self._db.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return None if row is None else str(row[0])

    def set(self, **values: str) -> None:
        """Set meta values (one transaction)."""
        with self._tx() as db:
            db.executemany(
                "INSERT INTO meta (key, value) VALUES (?, ?) "
                "ON CONFLICT(key) DO UPDATE SET value = excluded.value",
                list(values.items()),
            )

    def initialise(self, *, scan_id: str, config_digest: str, tiles: Iterable[str]) -> None:
        """Record a new scan and its tiles (all pending). Refuses a journal already in use."""
        if self.get("scan_id") is not None:
            raise JournalError(f"{self.path}: already holds scan {self.get('scan_id')}")
        now = _now()
        with self._tx() as db:
            db.executemany(
                "INSERT INTO meta (key, value) VALUES (?, ?)",
                [("scan_id", scan_id), ("config_digest", config_digest), ("status", "new")],
            )
            db.executemany(
                "INSERT INTO tiles (tile_id, idx, state, attempts, updated) VALUES (?, ?, ?, 0, ?)",
                [(t, i, "pending", now) for i, t in enumerate(tiles)],
            )
            db.execute(
                "INSERT INTO log (at, kind, tile_id, data) VALUES (?, 'scan_created', NULL, ?)",
                (now, json.dumps({"scan_id": scan_id})),
            )

    @property
    def status(self) -> ScanStatus:
        """The scan's status."""
        value = self.get("status") or "new"
        if value not in ("new", "running", "paused", "aborted", "finished"):
            raise JournalError(f"{self.path}: unknown scan status {value!r}")
        return value  # type: ignore[return-value]

    def set_status(self, status: ScanStatus, reason: str = "") -> None:
        """Change the scan's status and log why."""
        with self._tx() as db:
            db.execute(
                "INSERT INTO meta (key, value) VALUES ('status', ?) "
                "ON CONFLICT(key) DO UPDATE SET value = excluded.value",
                (status,),
            )
            db.execute(
                "INSERT INTO log (at, kind, tile_id, data) VALUES (?, 'status', NULL, ?)",
                (_now(), json.dumps({"status": status, "reason": reason})),
            )

    def log(self, kind: str, tile_id: str | None = None, **data: object) -> None:
        """Append a state change to the log."""
        with self._tx() as db:
            db.execute(
                "INSERT INTO log (at, kind, tile_id, data) VALUES (?, ?, ?, ?)",
                (_now(), kind, tile_id, json.dumps(data, default=str)),
            )

    def entries(self, kind: str | None = None) -> list[tuple[str, str | None, dict[str, object]]]:
        """Logged (kind, tile_id, data), oldest first, optionally of one kind."""
        sql = "SELECT kind, tile_id, data FROM log"
        rows = self._db.execute(
            sql + (" WHERE kind = ? ORDER BY id" if kind else " ORDER BY id"),
            (kind,) if kind else (),
        ).fetchall()
        return [(str(k), t, json.loads(d)) for k, t, d in rows]

    # ------------------------------------------------------------ tiles

    def tiles(self) -> list[TileRow]:
        """Every tile, in capture order."""
        rows = self._db.execute(
            "SELECT tile_id, idx, state, attempts FROM tiles ORDER BY idx"
        ).fetchall()
        return [TileRow(str(t), int(i), s, int(a)) for t, i, s, a in rows]

    def tile(self, tile_id: str) -> TileRow:
        """One tile's row."""
        row = self._db.execute(
            "SELECT tile_id, idx, state, attempts FROM tiles WHERE tile_id = ?", (tile_id,)
        ).fetchone()
        if row is None:
            raise JournalError(f"{self.path}: no tile {tile_id}")
        return TileRow(str(row[0]), int(row[1]), row[2], int(row[3]))

    def start_attempt(self, tile_id: str) -> int:
        """Mark ``tile_id`` capturing with a new attempt number (committed first); return it."""
        with self._tx() as db:
            row = db.execute("SELECT state, attempts FROM tiles WHERE tile_id = ?", (tile_id,))
            state, attempts = row.fetchone()
            if state == "done":
                raise JournalError(f"tile {tile_id} is already done")
            attempt = int(attempts) + 1
            db.execute(
                "UPDATE tiles SET state = 'capturing', attempts = ?, updated = ? WHERE tile_id = ?",
                (attempt, _now(), tile_id),
            )
            db.execute(
                "INSERT INTO log (at, kind, tile_id, data) VALUES (?, 'attempt', ?, ?)",
                (_now(), tile_id, json.dumps({"attempt": attempt})),
            )
        return attempt

    def mark_done(self, tile_id: str, **data: object) -> None:
        """Mark ``tile_id`` done (only after the archive holds it complete and verified)."""
        with self._tx() as db:
            db.execute(
                "UPDATE tiles SET state = 'done', updated = ? WHERE tile_id = ?", (_now(), tile_id)
            )
            db.execute(
                "INSERT INTO log (at, kind, tile_id, data) VALUES (?, 'tile_done', ?, ?)",
                (_now(), tile_id, json.dumps(data, default=str)),
            )

    def mark_pending(self, tile_id: str, reason: str) -> None:
        """Return a tile whose attempt failed to ``pending``; the attempt count stays."""
        with self._tx() as db:
            db.execute(
                "UPDATE tiles SET state = 'pending', updated = ? WHERE tile_id = ? "
                "AND state != 'done'",
                (_now(), tile_id),
            )
            db.execute(
                "INSERT INTO log (at, kind, tile_id, data) VALUES (?, 'attempt_failed', ?, ?)",
                (_now(), tile_id, json.dumps({"reason": reason})),
            )

    # ------------------------------------------------------------ light

    def light_on(
        self,
        *,
        src: str,
        level: float,
        x_mm: float,
        y_mm: float,
        boot: int,
        on_us: int,
        tile_id: str | None,
        attempt: int | None,
    ) -> int:
        """Journal a light that went on; returns the interval's id."""
        with self._tx() as db:
            cur = db.execute(
                "INSERT INTO light (tile_id, attempt, src, level, x_mm, y_mm, boot, on_us) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                (tile_id, attempt, src, level, x_mm, y_mm, boot, on_us),
            )
            return int(cur.lastrowid or 0)

    def light_off(self, interval_id: int, off_us: int, *, estimated: bool = False) -> None:
        """Close an interval."""
        with self._tx() as db:
            db.execute(
                "UPDATE light SET off_us = ?, estimated = ? WHERE id = ? AND off_us IS NULL",
                (off_us, int(estimated), interval_id),
            )

    def close_open_lights(self, max_on_us: dict[str, int]) -> int:
        """Close intervals a crash left open at their light's maximum on-time; return how many."""
        rows = self._db.execute("SELECT id, src, on_us FROM light WHERE off_us IS NULL").fetchall()
        for rid, src, on_us in rows:
            self.light_off(int(rid), int(on_us) + max_on_us.get(str(src), 0), estimated=True)
        return len(rows)

    def lights(self) -> list[LightRow]:
        """Every light interval, oldest first."""
        rows = self._db.execute(
            "SELECT src, level, x_mm, y_mm, boot, on_us, off_us, estimated, tile_id "
            "FROM light ORDER BY id"
        ).fetchall()
        return [
            LightRow(str(s), float(lv), float(x), float(y), int(b), int(on), off, bool(e), t)
            for s, lv, x, y, b, on, off, e, t in rows
        ]
