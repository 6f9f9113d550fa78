"""The asyncio device client: requests with ids and retries, real-time bytes, events.

One ``DeviceClient`` owns one link. Requests are stop-and-wait (PROTOCOL.md
4): one line in flight, others wait on a lock. A line is retransmitted with
the same id when neither its final reply nor a keepalive arrived within the
timeout, and at once on ``err N0`` E1, E2, E4 or E15; after ``retries``
retransmissions the request fails with ``DeviceUnresponsive``. Real-time
bytes bypass the queue, at most ``realtime_limit`` unanswered. Unsolicited
lines go to ``events()`` subscriptions and listeners. Garbled lines are
counted and logged, never raised.

Reconnect and re-home policy belong to the edge service; the client gives it
what it needs: ``boot`` from ``hello()``, ``DeviceRebooted`` when a BOOT event
or a changed boot counter is seen, ``DeviceDisconnected`` when the link dies.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import secrets
from collections.abc import Callable
from dataclasses import dataclass, field
from types import TracebackType

from edge.device.errors import (
    DeviceAlarm,
    DeviceDisconnected,
    DeviceRebooted,
    DeviceRejected,
    DeviceUnresponsive,
    ProtocolMismatch,
)
from edge.device.events import EventHub, EventSubscription, Listener
from edge.device.info import DeviceInfo
from edge.device.line_recovery import line_at_end
from edge.device.realtime_slots import RealtimeSlots
from edge.device.settings import ClientSettings
from edge.device.transport import FdTransport, open_serial
from protocol.codec import (
    MAX_ID,
    REALTIME_HOLD,
    REALTIME_RESUME,
    REALTIME_STATUS,
    REALTIME_STOP,
    DeviceLineError,
    DeviceStreamSplitter,
    encode_request,
    next_request_id,
    parse_device_line,
)
from protocol.codes import RETRANSMIT_AT_ONCE, ErrorCode
from protocol.messages import Alarm, Event, Keepalive, Reply, Status

log = logging.getLogger("edge.device")

_ALARM_CODES = frozenset({ErrorCode.ALARM_ACTIVE, ErrorCode.ESTOP_ACTIVE, ErrorCode.LIMIT_HIT})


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


@dataclass
class _Pending:
    id: int
    line: bytes
    future: asyncio.Future[Reply]
    wake: asyncio.Event = field(default_factory=asyncio.Event)
    resend: bool = False
    on_progress: Callable[[Keepalive], None] | None = None


class DeviceClient:
    """Client of one rig controller over one byte transport.

    Parameters
    ----------
    transport
        An unstarted ``FdTransport`` (``DeviceClient.open`` makes one from a port).
    settings
        Timing and limits.
    expected_boot
        Boot counter seen earlier in this session (by the edge service, before
        a reconnect); ``hello()`` raises ``DeviceRebooted`` if it changed.
    first_id
        Id of the first request. By default random, so that a new session's
        first line never matches the reply the device stored for the previous
        session's last request (PROTOCOL.md 5).

    Use as ``async with DeviceClient.open(port) as dev: await dev.connect()``.
    """

    def __init__(
        self,
        transport: FdTransport,
        settings: ClientSettings | None = None,
        *,
        expected_boot: int | None = None,
        first_id: int | None = None,
    ) -> None:
        self.settings = settings if settings is not None else ClientSettings()
        self.stats = LinkStats()
        self._transport = transport
        self._splitter = DeviceStreamSplitter()
        self._hub = EventHub(self.settings.event_queue)
        self._lock = asyncio.Lock()
        self._pending: _Pending | None = None
        self._id = (first_id if first_id is not None else secrets.randbelow(MAX_ID) + 1) - 1
        self._realtime = RealtimeSlots(
            self.settings.realtime_limit, self.settings.realtime_timeout_s
        )
        self._status_waiters: list[asyncio.Future[Status]] = []
        self._event_waiters: list[tuple[str, asyncio.Future[Event]]] = []
        self._expected_boot = expected_boot
        self._info: DeviceInfo | None = None
        self._reboot: DeviceRebooted | None = None
        self._mismatch: ProtocolMismatch | None = None
        self._last_seq: int | None = None
        self._last_write = 0.0
        self._closed: str | None = None
        self._heartbeat: asyncio.Task[None] | None = None
        self.alarm: Alarm | None = None
        self.last_status: Status | None = None

    # ------------------------------------------------------------ lifetime

    @classmethod
    def open(
        cls,
        port: str,
        settings: ClientSettings | None = None,
        *,
        expected_boot: int | None = None,
    ) -> DeviceClient:
        """A client on serial port (or pty) ``port``.

        Raises
        ------
        DeviceDisconnected
            If the port cannot be opened.
        """
        return cls(open_serial(port), settings, expected_boot=expected_boot)

    @property
    def port(self) -> str:
        """Name of the link (its path)."""
        return self._transport.name

    async def __aenter__(self) -> DeviceClient:
        loop = asyncio.get_running_loop()
        self._last_write = loop.time()
        self._transport.start(self._on_data, self._on_lost)
        if self.settings.heartbeat_s is not None:
            self._heartbeat = asyncio.create_task(self._heartbeat_loop(self.settings.heartbeat_s))
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.close()

    async def close(self) -> None:
        """Stop the heartbeat, fail what is outstanding, end subscriptions, close the link."""
        self._shutdown("client closed")
        if self._heartbeat is not None:
            self._heartbeat.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._heartbeat
            self._heartbeat = None

    @property
    def closed(self) -> bool:
        """True once the link is closed or lost."""
        return self._closed is not None

    def _shutdown(self, reason: str) -> None:
        if self._closed is not None:
            return
        self._closed = reason
        error = DeviceDisconnected(self.port, reason)
        if self._pending is not None and not self._pending.future.done():
            self._pending.future.set_exception(error)
        for status_waiter in self._status_waiters:
            if not status_waiter.done():
                status_waiter.set_exception(error)
        for _, event_waiter in self._event_waiters:
            if not event_waiter.done():
                event_waiter.set_exception(error)
        self._realtime.clear()
        self._hub.close()
        self._transport.close()

    def _on_lost(self, reason: str) -> None:
        log.warning("%s: link lost: %s", self.port, reason)
        self._shutdown(f"link lost ({reason})")
        if self._heartbeat is not None:
            self._heartbeat.cancel()

    # ------------------------------------------------------------ device info

    @property
    def info(self) -> DeviceInfo | None:
        """The last ``HELLO`` reply, or None before ``hello()``."""
        return self._info

    @property
    def boot(self) -> int | None:
        """Boot counter from the last ``hello()`` (else the ``expected_boot`` given)."""
        return self._info.boot if self._info is not None else self._expected_boot

    async def connect(self) -> DeviceInfo:
        """Section 6: let the port settle, send Ctrl-X and an empty line, then ``hello()``."""
        await asyncio.sleep(self.settings.connect_settle_s)
        self._write(REALTIME_STOP + b"\n")
        return await self.hello()

    async def hello(self) -> DeviceInfo:
        """Ask the device who it is; refuses an unknown protocol.

        Raises
        ------
        ProtocolMismatch
            If the device speaks a protocol version this host does not know.
        DeviceRebooted
            If the boot counter differs from the one seen before (``.info``
            holds the new reply; the client is usable again afterwards).
        """
        async with self._lock:
            if self._mismatch is not None:
                raise self._mismatch
            reply = await self._exchange("HELLO", (), None, check=True)
        try:
            info = DeviceInfo.from_reply(reply, port=self.port)
        except ProtocolMismatch as exc:
            self._mismatch = exc  # refuse to drive a device we do not understand
            raise
        previous = self.boot
        self._info = info
        self._reboot = None
        if previous is not None and previous != info.boot:
            raise DeviceRebooted(
                self.port, boot=info.boot, previous=previous, reset=info.reset, info=info
            )
        return info

    # ------------------------------------------------------------ requests

    async def request(
        self,
        verb: str,
        *args: str,
        timeout: float | None = None,
        check: bool = True,
        on_progress: Callable[[Keepalive], None] | None = None,
    ) -> Reply:
        """Send one request and return its final reply.

        Parameters
        ----------
        verb, args
            The command and its ``KEY=VALUE`` (or ``SEQ`` operation) tokens.
        timeout
            Seconds without a reply or keepalive before a retransmission
            (default ``settings.timeout_s``).
        check
            Raise on an ``err`` reply (default); with False it is returned.
        on_progress
            Called with each keepalive of this request (state, position,
            sequence step), e.g. for a progress display. Runs in the reader
            callback: keep it short.

        Raises
        ------
        DeviceRejected
            ``err`` reply (``DeviceAlarm`` for E9, E16, E17).
        DeviceUnresponsive
            No final reply after the retries.
        DeviceRebooted
            The board rebooted while the request was outstanding, or since,
            and ``hello()`` was not called yet.
        DeviceDisconnected
            The link closed.
        ValueError
            The line would break the framing (over 60 bytes, bad characters).
        """
        async with self._lock:
            if self._mismatch is not None:
                raise self._mismatch
            if self._reboot is not None:
                raise self._reboot
            return await self._exchange(verb, args, timeout, check=check, on_progress=on_progress)

    async def ping(self, *, timeout: float | None = None) -> float:
        """Round trip of one ``PING`` in seconds (loop clock), retries included."""
        loop = asyncio.get_running_loop()
        async with self._lock:  # time only the exchange, not the wait for the lock
            start = loop.time()
            await self._exchange("PING", (), timeout, check=True)
            return loop.time() - start

    async def _exchange(
        self,
        verb: str,
        args: tuple[str, ...],
        timeout: float | None,
        *,
        check: bool,
        on_progress: Callable[[Keepalive], None] | None = None,
    ) -> Reply:
        if self._closed is not None:
            raise DeviceDisconnected(self.port, self._closed)
        self._id = next_request_id(self._id)
        line = encode_request(self._id, verb, *args)
        text = " ".join((verb.upper(), *(a.upper() for a in args)))
        pending = _Pending(self._id, line, asyncio.get_running_loop().create_future())
        pending.on_progress = on_progress
        self._pending = pending
        try:
            reply = await self._await_final(pending, timeout or self.settings.timeout_s)
        finally:
            self._pending = None
        if reply.kind == "err" and check:
            if reply.code in _ALARM_CODES:
                raise DeviceAlarm(self.port, text, reply, self.alarm)
            raise DeviceRejected(self.port, text, reply)
        return reply

    async def _await_final(self, pending: _Pending, timeout: float) -> Reply:
        attempts = 1
        self._write(pending.line)
        self.stats.lines_sent += 1
        while True:
            if not pending.future.done() and not pending.resend:
                pending.wake.clear()
                try:
                    await asyncio.wait_for(pending.wake.wait(), timeout)
                except TimeoutError:
                    self.stats.timeouts += 1
                    pending.resend = True
            if pending.future.done():
                return pending.future.result()
            if pending.resend:
                if attempts > self.settings.retries:
                    raise DeviceUnresponsive(self.port, pending.line, attempts)
                pending.resend = False
                attempts += 1
                self.stats.retransmits += 1
                log.info("%s: retransmitting %r", self.port, pending.line)
                self._write(pending.line)
            # else: a keepalive arrived; wait again with a fresh timeout

    # ------------------------------------------------------------ real-time bytes

    async def status(self, *, timeout: float | None = None) -> Status:
        """Send ``?`` and return the ``st`` line that answers it (retried like a request)."""
        wait = timeout or self.settings.timeout_s
        loop = asyncio.get_running_loop()
        waiter: asyncio.Future[Status] = loop.create_future()
        self._status_waiters.append(waiter)
        try:
            for _ in range(self.settings.retries + 1):
                await self._send_realtime(REALTIME_STATUS)
                with contextlib.suppress(TimeoutError):
                    return await asyncio.wait_for(asyncio.shield(waiter), wait)
            raise DeviceUnresponsive(self.port, REALTIME_STATUS, self.settings.retries + 1)
        finally:
            if waiter in self._status_waiters:
                self._status_waiters.remove(waiter)
            if not waiter.done():
                waiter.cancel()

    async def hold(self, *, timeout: float | None = None) -> bool:
        """Send ``!``; True once ``ev HOLD`` confirms it (False: ignored, e.g. already held)."""
        return await self._realtime_with_event(REALTIME_HOLD, "HOLD", timeout)

    async def resume(self, *, timeout: float | None = None) -> bool:
        """Send ``~``; True once ``ev RESUME`` confirms it (False: there was no hold)."""
        return await self._realtime_with_event(REALTIME_RESUME, "RESUME", timeout)

    async def stop(self) -> None:
        """Send Ctrl-X at once: lights off, motion stops, the running request ends with E12.

        A safety stop never waits for a free real-time slot.
        """
        await self._send_realtime(REALTIME_STOP, bypass_limit=True)

    async def _realtime_with_event(self, byte: bytes, name: str, timeout: float | None) -> bool:
        await self._send_realtime(byte)
        # Registered only once the byte is written (no await in between), so
        # an earlier HOLD/RESUME cannot be taken for the answer to this one.
        waiter: asyncio.Future[Event] = asyncio.get_running_loop().create_future()
        entry = (name, waiter)
        self._event_waiters.append(entry)
        try:
            try:
                await asyncio.wait_for(waiter, timeout or self.settings.timeout_s)
            except TimeoutError:
                return False
            return True
        finally:
            if entry in self._event_waiters:
                self._event_waiters.remove(entry)

    async def _send_realtime(self, byte: bytes, *, bypass_limit: bool = False) -> None:
        loop = asyncio.get_running_loop()
        if not bypass_limit:
            await self._realtime.wait_for_room(loop)
        if self._closed is not None:
            raise DeviceDisconnected(self.port, self._closed)
        self._realtime.take(byte, loop.time())
        self.stats.realtime_sent += 1
        self.stats.realtime_expired = self._realtime.expired
        self._write(byte)

    @property
    def realtime_outstanding(self) -> int:
        """Real-time bytes sent and not yet answered (nor expired)."""
        self._realtime.purge(asyncio.get_running_loop().time())
        return len(self._realtime)

    async def _heartbeat_loop(self, interval: float) -> None:
        loop = asyncio.get_running_loop()
        while self._closed is None:
            idle = loop.time() - self._last_write
            if idle < interval:
                await asyncio.sleep(interval - idle)
                continue
            if not self._realtime.has_room(loop.time()):
                await asyncio.sleep(interval)  # skip a beat rather than queue behind
                continue
            try:
                await self._send_realtime(REALTIME_STATUS)
            except DeviceDisconnected:
                return

    # ------------------------------------------------------------ events

    def events(self) -> EventSubscription:
        """Subscribe to ``ev``, ``al`` and ``st`` lines from now on (an async iterator)."""
        return self._hub.subscribe()

    def add_listener(self, listener: Listener) -> Callable[[], None]:
        """Call ``listener(notice)`` for every ``ev``, ``al`` and ``st``; returns its remover.

        Listeners run inside the reader callback: keep them short and
        non-blocking; an exception in one is logged and ignored.
        """
        return self._hub.add_listener(listener)

    # ------------------------------------------------------------ input

    def _write(self, data: bytes) -> None:
        if self._closed is not None:
            raise DeviceDisconnected(self.port, self._closed)
        self._last_write = asyncio.get_running_loop().time()
        self._transport.write(data)

    def _on_data(self, data: bytes) -> None:
        for line in self._splitter.feed(data):
            try:
                msg = parse_device_line(line)
            except DeviceLineError as exc:
                self.stats.garbled += 1
                log.warning("%s: garbled device line (%s)", self.port, exc.reason)
                recovered = line_at_end(line)  # e.g. a BOOT event after a line cut by a reset
                if recovered is None:
                    continue
                log.warning("%s: took the whole line at its end: %r", self.port, recovered)
                msg = recovered
            try:
                self._dispatch(msg)
            except Exception:  # a bug in dispatch must not kill the reader
                log.exception("%s: failed to handle %r", self.port, msg)

    def _dispatch(self, msg: Reply | Keepalive | Event | Alarm | Status) -> None:
        pending = self._pending
        if isinstance(msg, Reply):
            if msg.kind == "err" and msg.code == ErrorCode.ABORTED:
                self._realtime.answer(REALTIME_STOP)
            if pending is not None and msg.id == pending.id:
                if not pending.future.done():
                    pending.future.set_result(msg)
                pending.wake.set()
            elif msg.id == 0 and msg.kind == "err" and msg.code in RETRANSMIT_AT_ONCE:
                if pending is not None and not pending.future.done():
                    pending.resend = True
                    pending.wake.set()
                else:
                    log.info("%s: err N0 E%d with nothing outstanding", self.port, msg.code)
            else:
                self.stats.stale += 1
            return
        if isinstance(msg, Keepalive):
            if pending is not None and msg.id == pending.id:
                self.stats.keepalives += 1
                pending.wake.set()
                if pending.on_progress is not None:
                    try:
                        pending.on_progress(msg)
                    except Exception:
                        log.exception("%s: progress callback failed on %r", self.port, msg)
            else:
                self.stats.stale += 1
            return
        self.stats.notices += 1
        if isinstance(msg, Status):
            self.last_status = msg
            self._realtime.answer(REALTIME_STATUS)
            for waiter in self._status_waiters:
                if not waiter.done():
                    waiter.set_result(msg)
        else:
            self._check_sequence(msg.seq, msg)
            if isinstance(msg, Alarm):
                self.alarm = msg
            else:
                self._on_event(msg)
        self._hub.publish(msg)

    def _check_sequence(self, seq: int, msg: Event | Alarm) -> None:
        if isinstance(msg, Event) and msg.name == "BOOT":
            self._last_seq = seq
            return
        if self._last_seq is not None:
            expected = next_request_id(self._last_seq)  # same 1..65535 wrap as ids
            if seq != expected:
                gap = (seq - expected) % MAX_ID
                self.stats.event_gaps += gap
                log.warning("%s: %d device event(s) lost before seq %d", self.port, gap, seq)
        self._last_seq = seq

    def _on_event(self, event: Event) -> None:
        if event.name in ("HOLD", "RESUME"):
            self._realtime.answer(REALTIME_HOLD if event.name == "HOLD" else REALTIME_RESUME)
        for name, waiter in self._event_waiters:
            if name == event.name and not waiter.done():
                waiter.set_result(event)
        if event.name == "BOOT":
            self._on_boot(event)

    def _on_boot(self, event: Event) -> None:
        boot = event.int_field("boot")
        previous = self.boot
        self.alarm = None
        self._realtime.clear()
        level = logging.INFO if previous is None else logging.WARNING
        log.log(level, "%s: device booted (boot=%s, was %s)", self.port, boot, previous)
        pending = self._pending
        if previous is None:
            # Nothing known to lose yet (e.g. the reset that opening the port
            # caused); the line in flight was lost in the restart: resend it.
            if pending is not None and not pending.future.done():
                pending.resend = True
                pending.wake.set()
            return
        error = DeviceRebooted(
            self.port, boot=boot, previous=previous, reset=event.fields.get("reset")
        )
        self._reboot = error
        if pending is not None and not pending.future.done():
            pending.future.set_exception(error)
            pending.wake.set()
