"""The bounded outbox between the scan and the broker.

The scan puts messages in without waiting; the publisher's drain task takes them out
whenever it is connected, and puts back what the broker did not acknowledge. Two
rules keep memory bounded however long the broker is away:

* a retained message replaces any queued message on the same topic (only the latest
  snapshot matters, and it must never be dropped);
* non-retained messages (events, replies) sit in a FIFO of ``capacity`` entries; when it
  is full the oldest is dropped and counted.

Messages leave in the order they were put in (a replaced retained message takes the
position of its newest version). Not thread-safe: use it from the event loop's thread.
"""

from __future__ import annotations

import asyncio
from collections import OrderedDict, deque
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class OutMessage:
    """One message waiting for the broker."""

    topic: str
    payload: bytes
    qos: int
    retain: bool


@dataclass(frozen=True, slots=True)
class _Entry:
    seq: int
    message: OutMessage


class Outbox:
    """Bounded, order-preserving outbox; see the module docstring for the rules."""

    def __init__(self, capacity: int) -> None:
        if capacity < 1:
            raise ValueError("outbox capacity must be >= 1")
        self._capacity = capacity
        self._seq = 0
        self._retained: OrderedDict[str, _Entry] = OrderedDict()
        self._fifo: deque[_Entry] = deque()
        self._nonempty = asyncio.Event()
        self.dropped = 0

    def __len__(self) -> int:
        return len(self._retained) + len(self._fifo)

    def put(self, message: OutMessage) -> None:
        """Queue ``message``; never blocks, never raises on a full outbox."""
        self._seq += 1
        entry = _Entry(self._seq, message)
        if message.retain:
            self._retained.pop(message.topic, None)
            self._retained[message.topic] = entry
        else:
            if len(self._fifo) >= self._capacity:
                self._fifo.popleft()
                self.dropped += 1
            self._fifo.append(entry)
        self._nonempty.set()

    def take(self) -> tuple[int, OutMessage] | None:
        """Remove and return the oldest message with its ticket (``None`` if empty).

        The caller publishes it and, if that fails, hands it back with :meth:`requeue`.
        """
        head_r = next(iter(self._retained.values()), None)
        head_f = self._fifo[0] if self._fifo else None
        if head_r is None and head_f is None:
            return None
        if head_f is None or (head_r is not None and head_r.seq < head_f.seq):
            assert head_r is not None
            del self._retained[head_r.message.topic]
            entry = head_r
        else:
            entry = self._fifo.popleft()
        if not self:
            self._nonempty.clear()
        return entry.seq, entry.message

    def requeue(self, taken: list[tuple[int, OutMessage]]) -> None:
        """Put back messages taken but not acknowledged, ahead of everything queued.

        Taken messages are older than anything still queued, so they go to the front
        in ticket order. A retained one whose topic has a newer queued version is
        dropped (the newer one wins); non-retained ones may push the oldest out.
        """
        for seq, message in sorted(taken, key=lambda item: item[0], reverse=True):
            entry = _Entry(seq, message)
            if message.retain:
                if message.topic in self._retained:
                    continue
                self._retained[message.topic] = entry
                self._retained.move_to_end(message.topic, last=False)
            else:
                self._fifo.appendleft(entry)
        while len(self._fifo) > self._capacity:
            self._fifo.popleft()
            self.dropped += 1
        if self:
            self._nonempty.set()

    async def wait_nonempty(self) -> None:
        """Return once there is something to send."""
        await self._nonempty.wait()
