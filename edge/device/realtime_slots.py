"""Book-keeping of unanswered real-time bytes (PROTOCOL.md 4, rule 2).

At most ``limit`` real-time bytes may be unanswered, so that one line (60
bytes) plus them never exceeds the 63 usable bytes of the device's receive
buffer. A byte is answered by what it causes (``st`` for ``?``, ``ev HOLD``
for ``!``, ``ev RESUME`` for ``~``, the final reply ``E12`` for Ctrl-X); one
that is never answered (``!`` during HOLD, for example) frees its slot after
``expire_s``.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections import deque


class RealtimeSlots:
    """Slots for real-time bytes in flight, in the order they were sent."""

    def __init__(self, limit: int, expire_s: float) -> None:
        self.limit, self.expire_s = limit, expire_s
        self._sent: deque[tuple[bytes, float]] = deque()
        self._freed = asyncio.Event()
        self.expired = 0

    def __len__(self) -> int:
        return len(self._sent)

    def purge(self, now: float) -> None:
        """Drop the slots whose answer is overdue (counted in ``expired``)."""
        while self._sent and self._sent[0][1] <= now:
            self._sent.popleft()
            self.expired += 1

    def has_room(self, now: float) -> bool:
        """True if one more byte may be sent now."""
        self.purge(now)
        return len(self._sent) < self.limit

    async def wait_for_room(self, loop: asyncio.AbstractEventLoop) -> None:
        """Return once a slot is free (answered or expired)."""
        while not self.has_room(loop.time()):
            self._freed.clear()
            wait = max(self._sent[0][1] - loop.time(), 0.0)
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._freed.wait(), wait)

    def take(self, byte: bytes, now: float) -> None:
        """Record ``byte`` as sent at ``now``."""
        self._sent.append((byte, now + self.expire_s))

    def answer(self, byte: bytes) -> None:
        """The oldest ``byte`` in flight was answered: free its slot."""
        for i, (sent, _) in enumerate(self._sent):
            if sent == byte:
                del self._sent[i]
                self._freed.set()
                return

    def clear(self) -> None:
        """Free every slot (the device restarted, or the link closed)."""
        self._sent.clear()
        self._freed.set()
