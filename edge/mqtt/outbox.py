"""The bounded outbox between the scan and the broker.

The scan puts messages in without waiting; the publisher's drain task takes them out
whenever it is connected. Two rules keep memory bounded however long the broker is away:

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

    def peek(self) -> tuple[int, OutMessage] | None:
        """The oldest message and its ticket, without removing it (``None`` if empty)."""
        head_r = next(iter(self._retained.values()), None)
        head_f = self._fifo[0] if self._fifo else None
        if head_r is None and head_f is None:
            return None
        if head_f is None or (head_r is not None and head_r.seq < head_f.seq):
            assert head_r is not None
            return head_r.seq, head_r.message
        return head_f.seq, head_f.message

    def ack(self, ticket: int, message: OutMessage) -> None:
        """Remove the message ``peek`` returned, once the broker has it.

        A retained message replaced in the meantime stays queued (its newer version
        has a new ticket), so the latest snapshot is always sent last.
        """
        if message.retain:
            entry = self._retained.get(message.topic)
            if entry is not None and entry.seq == ticket:
                del self._retained[message.topic]
        elif self._fifo and self._fifo[0].seq == ticket:
            self._fifo.popleft()
        if not self:
            self._nonempty.clear()

    async def wait_nonempty(self) -> None:
        """Return once there is something to send."""
        await self._nonempty.wait()
