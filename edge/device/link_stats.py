"""Counters of one device link."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class LinkStats:
    """Counters of one link, for logs and benchmarks."""

    lines_sent: int = 0
    retransmits: int = 0
    timeouts: int = 0
    keepalives: int = 0
    garbled: int = 0  # device lines with a bad CRC or syntax
    stale: int = 0  # replies and keepalives for no outstanding request
    realtime_sent: int = 0
    realtime_expired: int = 0  # real-time bytes never answered (as of the last one sent)
    event_gaps: int = 0  # missing ev/al sequence numbers
    notices: int = 0
