"""The asyncio device client: requests with ids and retries, real-time bytes, events.

One ``DeviceClient`` owns one link and puts its parts together: requests are
stop-and-wait with retransmission (``stop_and_wait.py``); real-time bytes
bypass the queue, at most ``realtime_limit`` unanswered
(``realtime_slots.py``), with a ``?`` heartbeat when the link is quiet
(``heartbeat.py``); unsolicited lines answer ``status()``/``hold()``/
``resume()`` (``notice_waiters.py``) and go to ``events()`` subscriptions and
listeners (``events.py``). Garbled lines are counted and logged, never raised
(``line_recovery.py`` takes a whole line from the end of one).

Reconnect and re-home policy belong to the edge service; the client gives it
what it needs: ``boot`` from ``hello()``, ``DeviceRebooted`` when a BOOT event
or a changed boot counter is seen (here), ``DeviceDisconnected`` when the link
dies.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable
from types import TracebackType

from edge.device.boot_watch import BootWatch
from edge.device.errors import (
    DeviceAlarm,
    DeviceDisconnected,
    DeviceRejected,
    DeviceUnresponsive,
)
from edge.device.events import EventHub, EventSubscription, Listener
from edge.device.heartbeat import Heartbeat
from edge.device.info import DeviceInfo
from edge.device.line_recovery import line_at_end
from edge.device.link_stats import LinkStats
from edge.device.notice_waiters import NoticeWaiters
from edge.device.realtime_slots import RealtimeSlots
from edge.device.settings import ClientSettings
from edge.device.stop_and_wait import StopAndWait
from edge.device.transport import FdTransport, open_serial
from protocol.codec import (
    REALTIME_HOLD,
    REALTIME_RESUME,
    REALTIME_STATUS,
    REALTIME_STOP,
    DeviceLineError,
    DeviceStreamSplitter,
    parse_device_line,
)
from protocol.codes import ErrorCode
from protocol.messages import Alarm, Event, Keepalive, Reply, Status

__all__ = ["DeviceClient", "LinkStats"]

log = logging.getLogger("edge.device")

_ALARM_CODES = frozenset({ErrorCode.ALARM_ACTIVE, ErrorCode.ESTOP_ACTIVE, ErrorCode.LIMIT_HIT})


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
        self._lock = asyncio.Lock()  # one line in flight; others wait here
        self._requests = StopAndWait(
            transport.name, self.settings.retries, self.stats, self._write, first_id
        )
        self._realtime = RealtimeSlots(
            self.settings.realtime_limit, self.settings.realtime_timeout_s
        )
        self._waiters = NoticeWaiters(transport.name, self.stats)
        self._boots = BootWatch(transport.name, expected_boot)
        self._last_write = 0.0
        self._closed: str | None = None
        self._heartbeat: Heartbeat | None = None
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
            self._heartbeat = Heartbeat(
                self.settings.heartbeat_s,
                last_write=lambda: self._last_write,
                is_open=lambda: self._closed is None,
                slots=self._realtime,
                send_status=lambda: self._send_realtime(REALTIME_STATUS),
            )
            self._heartbeat.start()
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
            await self._heartbeat.stop()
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
        pending = self._requests.pending
        if pending is not None:
            pending.fail(error)  # and wake it: it must not sit out its timeout first
        self._waiters.fail(error)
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
        return self._boots.info

    @property
    def boot(self) -> int | None:
        """Boot counter from the last ``hello()`` (else the ``expected_boot`` given)."""
        return self._boots.boot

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
            self._boots.refuse_unknown_protocol()
            reply = await self._exchange("HELLO", (), None, check=True)
        return self._boots.on_hello(reply)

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
            self._boots.refuse_after_reboot()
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
        text = " ".join((verb.upper(), *(a.upper() for a in args)))
        reply = await self._requests.send(
            verb, args, timeout or self.settings.timeout_s, on_progress
        )
        if reply.kind == "err" and check:
            if reply.code in _ALARM_CODES:
                raise DeviceAlarm(self.port, text, reply, self.alarm)
            raise DeviceRejected(self.port, text, reply)
        return reply

    # ------------------------------------------------------------ real-time bytes

    async def status(self, *, timeout: float | None = None) -> Status:
        """Send ``?`` and return the ``st`` line that answers it (retried like a request)."""
        wait = timeout or self.settings.timeout_s
        with self._waiters.next_status() as waiter:
            for _ in range(self.settings.retries + 1):
                await self._send_realtime(REALTIME_STATUS)
                with contextlib.suppress(TimeoutError):
                    return await asyncio.wait_for(asyncio.shield(waiter), wait)
            raise DeviceUnresponsive(self.port, REALTIME_STATUS, self.settings.retries + 1)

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
        with self._waiters.next_event(name) as waiter:
            try:
                await asyncio.wait_for(waiter, timeout or self.settings.timeout_s)
            except TimeoutError:
                return False
            return True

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
        if isinstance(msg, Reply):
            if msg.kind == "err" and msg.code == ErrorCode.ABORTED:
                self._realtime.answer(REALTIME_STOP)
            self._requests.on_reply(msg)
            return
        if isinstance(msg, Keepalive):
            self._requests.on_keepalive(msg)
            return
        self.stats.notices += 1
        if isinstance(msg, Status):
            self.last_status = msg
            self._realtime.answer(REALTIME_STATUS)
            self._waiters.on_status(msg)
        else:
            self._waiters.check_sequence(msg)
            if isinstance(msg, Alarm):
                self.alarm = msg
            else:
                self._on_event(msg)
        self._hub.publish(msg)

    def _on_event(self, event: Event) -> None:
        if event.name in ("HOLD", "RESUME"):
            self._realtime.answer(REALTIME_HOLD if event.name == "HOLD" else REALTIME_RESUME)
        self._waiters.on_event(event)
        if event.name == "BOOT":
            self._on_boot(event)

    def _on_boot(self, event: Event) -> None:
        previous = self.boot
        self.alarm = None
        self._realtime.clear()
        level = logging.INFO if previous is None else logging.WARNING
        log.log(
            level,
            "%s: device booted (boot=%s, was %s)",
            self.port,
            event.int_field("boot"),
            previous,
        )
        pending = self._requests.pending
        error = self._boots.on_boot_event(event)
        if pending is None:
            return
        if error is None:
            pending.resend_now()  # the line in flight was lost in the restart
        else:
            pending.fail(error)
