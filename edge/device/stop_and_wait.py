"""The one request in flight: its id, its retransmissions, its replies and keepalives.

Requests are stop-and-wait (PROTOCOL.md 4). A line is retransmitted with the
same id when neither its final reply nor a keepalive arrived within the
timeout, and at once on ``err N0`` E1, E2, E4 or E15; after ``retries``
retransmissions the request fails with ``DeviceUnresponsive``. Waiting for
the lock that keeps the line alone on the wire is the caller's part.
"""

from __future__ import annotations

import asyncio
import logging
import secrets
from collections.abc import Callable
from dataclasses import dataclass, field

from edge.device.errors import DeviceUnresponsive
from edge.device.link_stats import LinkStats
from protocol.codec import MAX_ID, encode_request, next_request_id
from protocol.codes import RETRANSMIT_AT_ONCE
from protocol.messages import Keepalive, Reply

log = logging.getLogger("edge.device")


@dataclass
class PendingRequest:
    """One line sent and not yet finally answered."""

    id: int
    line: bytes
    future: asyncio.Future[Reply]
    wake: asyncio.Event = field(default_factory=asyncio.Event)
    resend: bool = False
    on_progress: Callable[[Keepalive], None] | None = None

    def resend_now(self) -> bool:
        """Retransmit at once instead of after the timeout; False if already answered."""
        if self.future.done():
            return False
        self.resend = True
        self.wake.set()
        return True

    def fail(self, error: BaseException) -> None:
        """End the wait with ``error`` (unless already answered)."""
        if not self.future.done():
            self.future.set_exception(error)
            self.wake.set()


class StopAndWait:
    """Ids, retransmission and reply matching of one link's requests.

    Parameters
    ----------
    port
        Name of the link, for errors and logs.
    retries
        Retransmissions of one line before ``DeviceUnresponsive``.
    stats
        Counters to update (lines sent, retransmits, timeouts, keepalives, stale).
    write
        Puts bytes on the wire (raises ``DeviceDisconnected`` once the link is closed).
    first_id
        Id of the first request; None for a random one (PROTOCOL.md 5).
    """

    def __init__(
        self,
        port: str,
        retries: int,
        stats: LinkStats,
        write: Callable[[bytes], None],
        first_id: int | None = None,
    ) -> None:
        self._port = port
        self._retries = retries
        self._stats = stats
        self._write = write
        self._id = (first_id if first_id is not None else secrets.randbelow(MAX_ID) + 1) - 1
        self.pending: PendingRequest | None = None

    async def send(
        self,
        verb: str,
        args: tuple[str, ...],
        timeout: float,
        on_progress: Callable[[Keepalive], None] | None = None,
    ) -> Reply:
        """Send one request line and return its final reply (``ok`` or ``err``).

        ``timeout`` is in seconds without a reply or keepalive. Raises
        ``DeviceUnresponsive`` after the retries, ``ValueError`` for a line
        that would break the framing, and whatever ``fail`` was given.
        """
        self._id = next_request_id(self._id)
        line = encode_request(self._id, verb, *args)
        pending = PendingRequest(self._id, line, asyncio.get_running_loop().create_future())
        pending.on_progress = on_progress
        self.pending = pending
        try:
            return await self._await_final(pending, timeout)
        finally:
            self.pending = None

    async def _await_final(self, pending: PendingRequest, timeout: float) -> Reply:
        attempts = 1
        self._write(pending.line)
        self._stats.lines_sent += 1
        while True:
            if not pending.future.done() and not pending.resend:
                pending.wake.clear()
                try:
                    await asyncio.wait_for(pending.wake.wait(), timeout)
                except TimeoutError:
                    self._stats.timeouts += 1
                    pending.resend = True
            if pending.future.done():
                return pending.future.result()
            if pending.resend:
                if attempts > self._retries:
                    raise DeviceUnresponsive(self._port, pending.line, attempts)
                pending.resend = False
                attempts += 1
                self._stats.retransmits += 1
                log.info("%s: retransmitting %r", self._port, pending.line)
                self._write(pending.line)
            # else: a keepalive arrived; wait again with a fresh timeout

    def on_reply(self, msg: Reply) -> None:
        """A final reply came: it ends the pending request, asks for a resend, or is stale."""
        pending = self.pending
        if pending is not None and msg.id == pending.id:
            if not pending.future.done():
                pending.future.set_result(msg)
            pending.wake.set()
        elif msg.id == 0 and msg.kind == "err" and msg.code in RETRANSMIT_AT_ONCE:
            if pending is None or not pending.resend_now():
                log.info("%s: err N0 E%d with nothing outstanding", self._port, msg.code)
        else:
            self._stats.stale += 1

    def on_keepalive(self, msg: Keepalive) -> None:
        """A keepalive came: it restarts the pending request's timeout, or is stale."""
        pending = self.pending
        if pending is None or msg.id != pending.id:
            self._stats.stale += 1
            return
        self._stats.keepalives += 1
        pending.wake.set()
        if pending.on_progress is not None:
            try:
                pending.on_progress(msg)
            except Exception:
                log.exception("%s: progress callback failed on %r", self._port, msg)
