"""Operator control of a running scan: pause, resume and abort, from signals or MQTT.

Signals: SIGTSTP (Ctrl-Z) or SIGUSR1 pause, SIGCONT or SIGUSR2 resume, SIGINT
(Ctrl-C) or SIGTERM abort. A pause or abort mid-tile stops the rig at once
(Ctrl-X: lights off, motion decelerates) and the tile is captured again later.
"""

from __future__ import annotations

import asyncio
import signal
from collections.abc import Callable
from typing import Literal

Request = Literal["pause", "resume", "abort"]

PAUSE_SIGNALS = (signal.SIGTSTP, signal.SIGUSR1)
RESUME_SIGNALS = (signal.SIGCONT, signal.SIGUSR2)
ABORT_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class ScanControl:
    """The operator's wishes, as asyncio events the runner waits on."""

    def __init__(self) -> None:
        self.paused = False
        self.aborted = False
        self.reason = ""
        self.interrupt = asyncio.Event()  # set by pause or abort
        self._resumed = asyncio.Event()
        self.listeners: list[Callable[[Request, str], None]] = []

    def request(self, what: Request, reason: str = "") -> None:
        """Pause, resume or abort."""
        if what == "abort":
            self.aborted = True
            self.reason = reason or "abort requested"
            self.interrupt.set()
            self._resumed.set()
        elif what == "pause" and not self.paused:
            self.paused = True
            self.reason = reason or "pause requested"
            self._resumed.clear()
            self.interrupt.set()
        elif what == "resume" and self.paused:
            self.paused = False
            self.interrupt.clear()
            self._resumed.set()
        for listener in self.listeners:
            listener(what, reason)

    @property
    def stopping(self) -> bool:
        """True while a pause or abort is pending."""
        return self.paused or self.aborted

    async def wait_resumed(self) -> None:
        """Until resume (or abort)."""
        await self._resumed.wait()

    def install_signals(self, loop: asyncio.AbstractEventLoop) -> Callable[[], None]:
        """Route the signals to this control; returns a function that removes them."""
        table: list[tuple[signal.Signals, Request]] = [
            *((s, "pause") for s in PAUSE_SIGNALS),
            *((s, "resume") for s in RESUME_SIGNALS),
            *((s, "abort") for s in ABORT_SIGNALS),
        ]
        for sig, what in table:
            loop.add_signal_handler(sig, self.request, what, f"signal {sig.name}")

        def remove() -> None:
            for sig, _ in table:
                loop.remove_signal_handler(sig)

        return remove
