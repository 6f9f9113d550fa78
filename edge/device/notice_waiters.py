"""Waiters for the device's unsolicited lines, and the ``ev``/``al`` sequence check.

``status()`` waits for the next ``st`` line, ``hold()``/``resume()`` for the
next ``ev HOLD``/``ev RESUME``; every ``ev`` and ``al`` carries a sequence
number (PROTOCOL.md 3.3) whose gaps count lost notices. The fan-out to
subscribers is ``events.EventHub``'s.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Iterator
from contextlib import contextmanager

from edge.device.link_stats import LinkStats
from protocol.codec import MAX_ID, next_request_id
from protocol.messages import Alarm, Event, Status

log = logging.getLogger("edge.device")


class NoticeWaiters:
    """Futures waiting for an ``st`` line or a named ``ev``, and the last sequence number.

    Parameters
    ----------
    port
        Name of the link, for logs.
    stats
        Counters to update (``event_gaps``).
    """

    def __init__(self, port: str, stats: LinkStats) -> None:
        self._port = port
        self._stats = stats
        self._status: list[asyncio.Future[Status]] = []
        self._events: list[tuple[str, asyncio.Future[Event]]] = []
        self._last_seq: int | None = None

    @contextmanager
    def next_status(self) -> Iterator[asyncio.Future[Status]]:
        """A future for the next ``st`` line, registered while the block runs."""
        waiter: asyncio.Future[Status] = asyncio.get_running_loop().create_future()
        self._status.append(waiter)
        try:
            yield waiter
        finally:
            if waiter in self._status:
                self._status.remove(waiter)
            if not waiter.done():
                waiter.cancel()

    @contextmanager
    def next_event(self, name: str) -> Iterator[asyncio.Future[Event]]:
        """A future for the next ``ev`` called ``name``, registered while the block runs."""
        waiter: asyncio.Future[Event] = asyncio.get_running_loop().create_future()
        entry = (name, waiter)
        self._events.append(entry)
        try:
            yield waiter
        finally:
            if entry in self._events:
                self._events.remove(entry)

    def on_status(self, msg: Status) -> None:
        """Answer every ``st`` waiter with ``msg``."""
        for waiter in self._status:
            if not waiter.done():
                waiter.set_result(msg)

    def on_event(self, event: Event) -> None:
        """Answer every waiter for ``event``'s name."""
        for name, waiter in self._events:
            if name == event.name and not waiter.done():
                waiter.set_result(event)

    def check_sequence(self, msg: Event | Alarm) -> None:
        """Count and log the notices lost before ``msg`` (a ``BOOT`` event restarts the count)."""
        seq = msg.seq
        if isinstance(msg, Event) and msg.name == "BOOT":
            self._last_seq = seq
            return
        if self._last_seq is not None:
            expected = next_request_id(self._last_seq)  # same 1..65535 wrap as ids
            if seq != expected:
                gap = (seq - expected) % MAX_ID
                self._stats.event_gaps += gap
                log.warning("%s: %d device event(s) lost before seq %d", self._port, gap, seq)
        self._last_seq = seq

    def fail(self, error: BaseException) -> None:
        """End every wait with ``error`` (the link closed)."""
        for status_waiter in self._status:
            if not status_waiter.done():
                status_waiter.set_exception(error)
        for _, event_waiter in self._events:
            if not event_waiter.done():
                event_waiter.set_exception(error)
