"""Structured logs of the scan: JSON lines in ``<archive>/logs/scan.jsonl``.

One object per line: ``at`` (UTC), ``level``, ``event`` and its fields. Lines
are flushed as written, so a ``kill -9`` loses at most the line being written.
Warnings of the device layer (retransmits, garbled lines) are copied in.
"""

from __future__ import annotations

import json
import logging
from datetime import UTC, datetime
from pathlib import Path
from typing import TextIO


class ScanLog:
    """Appends JSON lines to ``path``."""

    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._f: TextIO | None = path.open("a", encoding="utf-8")
        self._handler = _Forward(self)
        self.failed = False

    def write(self, event: str, level: str = "info", **fields: object) -> None:
        """Write one line (a full disk loses log lines, never the scan)."""
        if self._f is None:
            return
        at = datetime.now(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")
        line = json.dumps({"at": at, "level": level, "event": event, **fields}, default=str)
        try:
            self._f.write(line + "\n")
            self._f.flush()
        except OSError:
            self.failed = True

    def attach(self, logger: logging.Logger) -> None:
        """Copy ``logger``'s warnings and errors into this log."""
        logger.addHandler(self._handler)

    def close(self) -> None:
        """Detach and close."""
        for name in ("edge.device", "edge.mqtt"):
            logging.getLogger(name).removeHandler(self._handler)
        if self._f is not None:
            try:
                self._f.close()
            except OSError:
                self.failed = True
            self._f = None


class _Forward(logging.Handler):
    def __init__(self, log: ScanLog) -> None:
        super().__init__(logging.INFO)
        self._log = log

    def emit(self, record: logging.LogRecord) -> None:
        self._log.write(
            "library", record.levelname.lower(), logger=record.name, message=record.getMessage()
        )
