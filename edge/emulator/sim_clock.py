"""Simulated time of the twin: real monotonic time multiplied by ``speed``.

Two origins: the emulator's start (light log, control channel) and the
device's last boot (the ``t=`` of protocol lines, which restarts at a reset).
"""

from __future__ import annotations

import asyncio
import time


class SimClock:
    """Simulated clock running ``speed`` times faster than real time."""

    def __init__(self, speed: float = 1.0) -> None:
        if speed <= 0:
            raise ValueError(f"speed must be > 0, got {speed}")
        self.speed = speed
        self._start_ns = time.monotonic_ns()
        self._boot_s = 0.0  # emulator seconds at the last boot

    def now(self) -> float:
        """Simulated seconds since the emulator started."""
        return (time.monotonic_ns() - self._start_ns) * 1e-9 * self.speed

    def reboot(self) -> None:
        """Make ``boot_us`` count from now (a device reset)."""
        self._boot_s = self.now()

    @property
    def boot_s(self) -> float:
        """Emulator seconds at which the device last booted."""
        return self._boot_s

    def emu_us(self, t: float) -> int:
        """Emulator time ``t`` (s) as integer µs since the emulator started."""
        return int(t * 1e6)

    def boot_us(self, t: float) -> int:
        """Emulator time ``t`` (s) as integer µs since the last boot (the wire ``t=``)."""
        return round((t - self._boot_s) * 1e6)

    def real_delay(self, t: float) -> float:
        """Real seconds from now until simulated emulator time ``t``."""
        return max(0.0, (t - self.now()) / self.speed)

    async def sleep_until(self, t: float) -> None:
        """Sleep until simulated emulator time ``t`` (s)."""
        delay = self.real_delay(t)
        if delay > 0:
            await asyncio.sleep(delay)
