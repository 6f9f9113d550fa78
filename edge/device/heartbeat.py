"""The host's heartbeat: a real-time ``?`` whenever the link has been quiet too long.

A device armed with ``HB T=<ms>`` stops and alarms when it hears nothing for
that long, so the client sends ``?`` after ``interval`` seconds without any
byte written. A beat is skipped rather than queued behind full real-time
slots: a queued ``?`` would come late anyway, and the next beat is near.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Awaitable, Callable

from edge.device.errors import DeviceDisconnected
from edge.device.realtime_slots import RealtimeSlots


class Heartbeat:
    """A task that sends ``?`` after ``interval`` seconds of silence, until stopped.

    Parameters
    ----------
    interval
        Seconds without a written byte before a ``?`` is sent.
    last_write
        Loop time (seconds) of the last byte written.
    is_open
        False once the link is closed.
    slots
        The link's real-time slots (a beat waits for none).
    send_status
        Sends one ``?`` (raises ``DeviceDisconnected`` once the link is closed).
    """

    def __init__(
        self,
        interval: float,
        *,
        last_write: Callable[[], float],
        is_open: Callable[[], bool],
        slots: RealtimeSlots,
        send_status: Callable[[], Awaitable[None]],
    ) -> None:
        self._interval = interval
        self._last_write = last_write
        self._is_open = is_open
        self._slots = slots
        self._send_status = send_status
        self._task: asyncio.Task[None] | None = None

    def start(self) -> None:
        """Start beating (inside the running loop)."""
        self._task = asyncio.create_task(self._run())

    def cancel(self) -> None:
        """Ask the task to stop (from a callback, where nothing can be awaited)."""
        if self._task is not None:
            self._task.cancel()

    async def stop(self) -> None:
        """Stop the task and wait for it to end."""
        if self._task is None:
            return
        self._task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await self._task
        self._task = None

    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        while self._is_open():
            idle = loop.time() - self._last_write()
            if idle < self._interval:
                await asyncio.sleep(self._interval - idle)
                continue
            if not self._slots.has_room(loop.time()):
                await asyncio.sleep(self._interval)  # skip a beat rather than queue behind
                continue
            try:
                await self._send_status()
            except DeviceDisconnected:
                return
