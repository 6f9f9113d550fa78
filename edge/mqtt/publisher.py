"""``FleetPublisher``: the rig's one connection to the fleet broker.

The edge service calls :meth:`FleetPublisher.update_state`, :meth:`~FleetPublisher.event`
and :meth:`~FleetPublisher.reply`; they only put messages into the bounded
:class:`~edge.mqtt.outbox.Outbox` and return, so the scan never waits on the broker.
A background task connects, drains the outbox, publishes the heartbeat and receives
commands, and reconnects with exponential backoff. After every (re)connect it
re-subscribes, publishes ``online`` and the latest snapshot, and re-announces Home
Assistant discovery; it does so again whenever HA announces ``online``.

Call the methods from the event loop's thread (they are not thread-safe).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import random
from collections.abc import AsyncIterator
from dataclasses import dataclass
from datetime import datetime
from types import TracebackType
from typing import Self, TypedDict, Unpack

import aiomqtt

from edge.mqtt.commands import Refusal, ReplyLog, check_command
from edge.mqtt.config import MqttConfig
from edge.mqtt.discovery import discovery_messages
from edge.mqtt.messages import (
    CommandKind,
    CommandReply,
    ErrorInfo,
    EventKind,
    FringeExposureInfo,
    Heartbeat,
    LightDose,
    RigCommand,
    RigEvent,
    RigState,
    RigStatus,
    Scalar,
    utc_now,
)
from edge.mqtt.outbox import Outbox, OutMessage
from edge.mqtt.topics import AVAILABLE, NOT_AVAILABLE, RigTopics, ha_status_topic

log = logging.getLogger(__name__)

_COMMAND_QUEUE = 32
_IN_FLIGHT = 16  # below paho's default max_inflight_messages (20)


class StatusChanges(TypedDict, total=False):
    """Fields of :class:`RigStatus` the edge may change with ``update_state``."""

    state: RigState
    painting: str | None
    tile_index: int | None
    tiles_total: int | None
    eta: datetime | None
    last_error: ErrorInfo | None
    light_dose: LightDose
    fringe_exposure: FringeExposureInfo | None
    firmware_version: str | None


@dataclass
class PublisherStats:
    """Counters for diagnostics and the benchmark."""

    connects: int = 0
    connect_failures: int = 0
    published: int = 0
    malformed_commands: int = 0
    commands_received: int = 0
    discovery_announcements: int = 0


class FleetPublisher:
    """Publishes one rig's status to the fleet broker and receives its commands.

    Parameters
    ----------
    config
        Broker, credentials and identity.
    software_version
        paintscan version shown in the snapshot and in HA's device block.
    firmware_version
        Controller firmware version, if already known (``update_state`` may set it).
    flush_timeout_s
        On a clean exit, how long to wait for the outbox to drain before giving up.
    """

    def __init__(
        self,
        config: MqttConfig,
        *,
        software_version: str,
        firmware_version: str | None = None,
        flush_timeout_s: float = 5.0,
    ) -> None:
        self._config = config
        self._topics = RigTopics(config.site, config.rig)
        self._software_version = software_version
        self._flush_timeout_s = flush_timeout_s
        self._outbox = Outbox(config.outbox_size)
        self._status = RigStatus(
            site=config.site,
            rig=config.rig,
            software_version=software_version,
            firmware_version=firmware_version,
            updated_at=utc_now(),
        )
        self._commands: asyncio.Queue[RigCommand | None] = asyncio.Queue(_COMMAND_QUEUE)
        self._replies = ReplyLog()
        self._connected = asyncio.Event()
        self._stopping = asyncio.Event()
        self._flushed = asyncio.Event()
        self._closing = False
        self._runner: asyncio.Task[None] | None = None
        self._heartbeat_seq = 0
        self._in_flight = 0
        self.stats = PublisherStats()
        self.last_connect_error: str | None = None
        # Commands need an authenticated connection: without a user name anyone the
        # broker lets in could move the rig, so the rig does not listen at all.
        self._accept_commands = config.username is not None

    # ----------------------------------------------------------------- lifecycle
    async def __aenter__(self) -> Self:
        self._runner = asyncio.create_task(self._run(), name=f"mqtt-{self._topics.base}")
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.close()

    async def close(self) -> None:
        """Publish ``offline`` (state and availability), flush, and disconnect."""
        if self._runner is None or self._closing:
            return
        self._closing = True
        self._put_status(self._status.model_copy(update={"state": RigState.OFFLINE}))
        self._put(self._topics.availability, NOT_AVAILABLE.encode(), qos=1, retain=True)
        if self._connected.is_set():
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._flushed.wait(), self._flush_timeout_s)
        self._stopping.set()
        try:
            await asyncio.wait_for(asyncio.shield(self._runner), self._flush_timeout_s)
        except TimeoutError:
            self._runner.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._runner
        with contextlib.suppress(asyncio.QueueFull):
            self._commands.put_nowait(None)

    @property
    def topics(self) -> RigTopics:
        """This rig's topics."""
        return self._topics

    @property
    def status(self) -> RigStatus:
        """The latest snapshot (what the retained ``state`` topic will hold)."""
        return self._status

    @property
    def connected(self) -> bool:
        """Whether the broker connection is up right now."""
        return self._connected.is_set()

    @property
    def queued(self) -> int:
        """Messages not yet acknowledged by the broker (in the outbox or in flight)."""
        return len(self._outbox) + self._in_flight

    @property
    def dropped(self) -> int:
        """Non-retained messages dropped because the outbox was full."""
        return self._outbox.dropped

    async def wait_connected(self, timeout: float) -> None:
        """Wait until connected (for start-up checks and tests; the scan need not)."""
        await asyncio.wait_for(self._connected.wait(), timeout)

    async def wait_drained(self, timeout: float) -> None:
        """Wait until the outbox is empty while connected."""
        async with asyncio.timeout(timeout):
            while self.queued or not self._connected.is_set():
                await asyncio.sleep(0.01)

    # ------------------------------------------------------------ edge interface
    def update_state(self, **changes: Unpack[StatusChanges]) -> RigStatus:
        """Change the snapshot, queue it for publishing (retained), and return it.

        Raises ``pydantic.ValidationError`` if a value is invalid (a programming
        error in the caller, so it is not swallowed).
        """
        data = self._status.model_dump()
        data.update(changes)
        data["updated_at"] = utc_now()
        status = RigStatus.model_validate(data)
        self._put_status(status)
        return status

    def event(
        self,
        kind: EventKind,
        *,
        tile_index: int | None = None,
        detail: str = "",
        data: dict[str, Scalar] | None = None,
    ) -> RigEvent:
        """Queue an event (not retained; dropped oldest-first if the outbox overflows)."""
        ev = RigEvent(
            kind=kind,
            site=self._topics.site,
            rig=self._topics.rig,
            at=utc_now(),
            painting=self._status.painting,
            tile_index=tile_index,
            detail=detail,
            data=data or {},
        )
        self._put(self._topics.event, ev.to_json(), qos=1, retain=False)
        return ev

    def reply(self, command: RigCommand, ok: bool, detail: str = "") -> CommandReply:
        """Answer ``command`` on ``.../cmd/reply`` with its correlation id."""
        reply = CommandReply(
            correlation_id=command.correlation_id,
            command=command.command,
            ok=ok,
            detail=detail,
            site=self._topics.site,
            rig=self._topics.rig,
            at=utc_now(),
            status=self._status if command.command is CommandKind.STATUS else None,
        )
        self._send_reply(reply)
        return reply

    async def commands(self) -> AsyncIterator[RigCommand]:
        """Validated pause/resume/abort commands, until the publisher closes.

        ``status`` requests are answered by the publisher itself from the snapshot.
        """
        while True:
            cmd = await self._commands.get()
            if cmd is None:
                return
            yield cmd

    # ------------------------------------------------------------------ internals
    def _put(self, topic: str, payload: bytes, *, qos: int, retain: bool) -> None:
        self._outbox.put(OutMessage(topic, payload, qos, retain))

    def _put_status(self, status: RigStatus) -> None:
        self._status = status
        self._put(self._topics.state, status.to_json(), qos=1, retain=True)

    def _send_reply(self, reply: CommandReply) -> None:
        self._replies.note_reply(reply)
        self._put(self._topics.cmd_reply, reply.to_json(), qos=1, retain=False)

    def _announce_discovery(self) -> None:
        if not self._config.ha_discovery:
            return
        prefix = self._config.discovery_prefix
        for msg in discovery_messages(
            self._topics,
            prefix,
            software_version=self._software_version,
            firmware_version=self._status.firmware_version,
        ):
            self._put(msg.topic, msg.payload(), qos=1, retain=True)
        self.stats.discovery_announcements += 1

    def _handle_command(self, payload: bytes) -> None:
        self.stats.commands_received += 1
        checked = check_command(
            payload, site=self._topics.site, rig=self._topics.rig, now=utc_now()
        )
        if isinstance(checked, Refusal):
            self.stats.malformed_commands += 1
            log.warning("refused command: %s", checked.reply.detail)
            self._send_reply(checked.reply)
            return
        cid = checked.correlation_id
        if self._replies.seen(cid):
            previous = self._replies.reply_for(cid)
            if previous is not None:
                self._put(self._topics.cmd_reply, previous.to_json(), qos=1, retain=False)
            return
        self._replies.note_request(cid)
        if checked.command is CommandKind.STATUS:
            self._put_status(self._status)
            self.reply(checked, True, "status snapshot attached")
            return
        try:
            self._commands.put_nowait(checked)
        except asyncio.QueueFull:
            self.reply(checked, False, "rig busy: too many commands waiting")

    def _client(self) -> aiomqtt.Client:
        cfg = self._config
        tls_context = cfg.tls.ssl_context() if cfg.tls is not None else None
        client = aiomqtt.Client(
            cfg.host,
            cfg.port,
            username=cfg.username,
            password=cfg.resolved_password(),
            identifier=f"paintscan-{self._topics.site}-{self._topics.rig}",
            will=aiomqtt.Will(self._topics.availability, NOT_AVAILABLE, qos=1, retain=True),
            keepalive=cfg.keepalive_s,
            clean_session=True,
            tls_context=tls_context,
            tls_insecure=cfg.tls.insecure if cfg.tls is not None else None,
            timeout=max(5.0, float(cfg.keepalive_s)),
        )
        # aiomqtt warns above this many pending calls; our window is deliberate.
        client.pending_calls_threshold = _IN_FLIGHT + 4
        return client

    async def _run(self) -> None:
        delay = self._config.reconnect_min_s
        while not self._stopping.is_set():
            try:
                async with self._client() as client:
                    self.stats.connects += 1
                    self.last_connect_error = None
                    delay = self._config.reconnect_min_s
                    await self._session(client)
                return
            except aiomqtt.MqttError as exc:
                self.stats.connect_failures += 1
                self.last_connect_error = str(exc)
                log.warning("broker %s:%s: %s", self._config.host, self._config.port, exc)
            except Exception:
                # A bug here must not end monitoring for the rest of an overnight scan.
                self.stats.connect_failures += 1
                log.exception("MQTT session failed")
            finally:
                self._connected.clear()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._stopping.wait(), delay * random.uniform(0.8, 1.2))
            delay = min(delay * 2, self._config.reconnect_max_s)

    async def _session(self, client: aiomqtt.Client) -> None:
        subscriptions: list[tuple[str, int]] = []
        if self._accept_commands:
            subscriptions.append((self._topics.cmd, 1))
        elif self.stats.connects == 1:
            log.warning("no MQTT username configured: remote commands are disabled")
        if self._config.ha_discovery:
            subscriptions.append((ha_status_topic(self._config.discovery_prefix), 1))
        if subscriptions:
            await client.subscribe(subscriptions)
        await client.publish(self._topics.availability, AVAILABLE, qos=1, retain=True)
        if not self._closing:
            self._announce_discovery()
            self._put_status(self._status)
        self._connected.set()  # only now: subscriptions and announcements are in place
        tasks = [
            asyncio.create_task(self._drain(client)),
            asyncio.create_task(self._receive(client)),
            asyncio.create_task(self._heartbeat()),
            asyncio.create_task(self._stopping.wait()),
        ]
        try:
            done, _ = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
        for task in done:
            exc = task.exception()
            if exc is not None:
                raise exc
        if self._closing and not self._flushed.is_set():
            # Closed before the flush could finish (e.g. right after connecting): send
            # the offline messages now, since leaving cleanly cancels the will.
            with contextlib.suppress(aiomqtt.MqttError, TimeoutError):
                async with asyncio.timeout(self._flush_timeout_s):
                    await self._drain(client, until_empty=True)

    async def _drain(self, client: aiomqtt.Client, *, until_empty: bool = False) -> None:
        """Publish from the outbox, up to ``_IN_FLIGHT`` QoS 1 messages awaiting PUBACK.

        A window instead of one at a time: the latency of a message then does not
        include the round trips of the messages queued before it.
        """
        in_flight: dict[asyncio.Task[None], tuple[int, OutMessage]] = {}
        wake: asyncio.Task[None] | None = None
        try:
            while True:
                while len(in_flight) < _IN_FLIGHT and (item := self._outbox.take()) is not None:
                    msg = item[1]
                    task = asyncio.create_task(
                        client.publish(msg.topic, msg.payload, qos=msg.qos, retain=msg.retain)
                    )
                    in_flight[task] = item
                self._in_flight = len(in_flight)
                if not in_flight:
                    if self._closing:
                        self._flushed.set()
                    if until_empty:
                        return
                waiters: set[asyncio.Task[None]] = set(in_flight)
                if len(in_flight) < _IN_FLIGHT:
                    if wake is None or wake.done():
                        wake = asyncio.create_task(self._outbox.wait_nonempty())
                    waiters.add(wake)
                done, _ = await asyncio.wait(waiters, return_when=asyncio.FIRST_COMPLETED)
                for task in done:
                    if task is wake:
                        continue
                    if task.cancelled():
                        raise aiomqtt.MqttError("publish cancelled")
                    exc = task.exception()
                    if exc is not None:
                        raise exc  # the finally below puts the message back
                    del in_flight[task]
                    self.stats.published += 1
        finally:
            if wake is not None:
                wake.cancel()
            for task in in_flight:
                task.cancel()
            await asyncio.gather(*in_flight, return_exceptions=True)
            unacked = [
                item
                for task, item in in_flight.items()
                if task.cancelled() or task.exception() is not None
            ]
            self.stats.published += len(in_flight) - len(unacked)
            self._outbox.requeue(unacked)
            self._in_flight = 0

    async def _receive(self, client: aiomqtt.Client) -> None:
        ha_status = (
            ha_status_topic(self._config.discovery_prefix) if self._config.ha_discovery else None
        )
        async for message in client.messages:
            payload = message.payload
            raw = payload if isinstance(payload, bytes) else str(payload).encode()
            if message.topic.matches(self._topics.cmd):
                self._handle_command(raw)
            elif (
                ha_status is not None
                and message.topic.matches(ha_status)
                and raw.strip() == b"online"
                and not self._closing
            ):
                self._announce_discovery()
                self._put_status(self._status)

    async def _heartbeat(self) -> None:
        interval = self._config.heartbeat_s
        while True:
            beat = Heartbeat(at=utc_now(), seq=self._heartbeat_seq, interval_s=interval)
            self._heartbeat_seq += 1
            self._put(self._topics.heartbeat, beat.to_json(), qos=0, retain=True)
            await asyncio.sleep(interval)
