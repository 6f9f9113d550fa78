"""Fan-out of the device's unsolicited lines (``ev``, ``al``, ``st``) to subscribers."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import AsyncIterator, Callable

from protocol.messages import Alarm, Event, Status

log = logging.getLogger("edge.device")

Notice = Event | Alarm | Status
Listener = Callable[[Notice], None]


class EventSubscription:
    """One consumer of device notices: an async iterator over ``Event | Alarm | Status``.

    Registered when created, so nothing sent after ``DeviceClient.events()``
    returns is missed. Iteration ends when the client closes. If the consumer
    falls ``maxsize`` behind, the oldest notices are dropped and counted in
    ``dropped``.
    """

    def __init__(self, hub: EventHub, maxsize: int) -> None:
        self._hub = hub
        self._queue: asyncio.Queue[Notice | None] = asyncio.Queue(maxsize)
        self.dropped = 0

    def _put(self, item: Notice | None) -> None:
        while True:
            try:
                self._queue.put_nowait(item)
                return
            except asyncio.QueueFull:
                self._queue.get_nowait()
                self.dropped += 1

    def __aiter__(self) -> AsyncIterator[Notice]:
        return self

    async def __anext__(self) -> Notice:
        item = await self._queue.get()
        if item is None:
            self._queue.put_nowait(None)  # stay ended for further calls
            raise StopAsyncIteration
        return item

    async def next(self, timeout: float) -> Notice | None:
        """The next notice, or None if none came within ``timeout`` seconds or the client closed."""
        try:
            return await asyncio.wait_for(self.__anext__(), timeout)
        except (TimeoutError, StopAsyncIteration):
            return None

    def close(self) -> None:
        """Stop receiving notices."""
        self._hub.unsubscribe(self)
        self._put(None)

    def __enter__(self) -> EventSubscription:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class EventHub:
    """Delivers each notice to every subscription and listener callback."""

    def __init__(self, maxsize: int) -> None:
        self._maxsize = maxsize
        self._subs: list[EventSubscription] = []
        self._listeners: list[Listener] = []

    def subscribe(self) -> EventSubscription:
        """A new subscription, receiving from now on."""
        sub = EventSubscription(self, self._maxsize)
        self._subs.append(sub)
        return sub

    def unsubscribe(self, sub: EventSubscription) -> None:
        """Remove ``sub`` (no error if already gone)."""
        if sub in self._subs:
            self._subs.remove(sub)

    def add_listener(self, listener: Listener) -> Callable[[], None]:
        """Call ``listener(notice)`` for each notice; returns a function that removes it."""
        self._listeners.append(listener)

        def remove() -> None:
            if listener in self._listeners:
                self._listeners.remove(listener)

        return remove

    def publish(self, notice: Notice) -> None:
        """Hand ``notice`` to everyone; a failing listener is logged, never propagated."""
        for sub in list(self._subs):
            sub._put(notice)
        for listener in list(self._listeners):
            try:
                listener(notice)
            except Exception:
                log.exception("device event listener %r failed on %r", listener, notice)

    def close(self) -> None:
        """End every subscription."""
        for sub in list(self._subs):
            sub.close()
