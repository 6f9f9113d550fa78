"""The twin's serial port: a pty with 250000-baud wire timing, a 64-byte
receive buffer and byte-level faults.

Two threads do the blocking I/O so that sub-millisecond wire delays are kept
with ``time.sleep`` (asyncio's selector rounds timeouts to milliseconds):

- the receive thread reads what the host wrote, lets each byte "arrive" after
  its wire time (10 bits at 250000 baud, divided by the simulation speed),
  applies the receive faults, and hands the bytes to the event loop;
- the transmit thread sends the device's lines at the wire rate, applying the
  transmit faults.

While the device hangs (fault ``hang``) nothing is delivered: bytes pile up in
the modelled 64-byte ring (63 usable, as in the Arduino core) and the excess is
lost, which the device notices as a receive overrun when it comes back.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import queue
import random
import select
import threading
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from protocol.codec import BAUD

BITS_PER_BYTE = 10
RX_RING_USABLE = 63


@dataclass
class LinkFaults:
    """Byte-level faults, applied in both directions; seeded for repeatable runs."""

    drop: float = 0.0
    garble: float = 0.0
    delay_ms: float = 0.0
    hang: bool = False
    seed: int = 0


class SerialLink:
    """A pty pair whose master side is the twin's UART.

    Parameters
    ----------
    loop
        The event loop that runs the twin; received bytes are delivered there.
    on_receive
        Called in the loop with ``(data, overrun)``: the bytes, and True if
        input was lost before them.
    speed
        Simulation speed factor; wire times are divided by it.
    link_path
        Where to symlink the pty's slave device, or None.
    """

    def __init__(
        self,
        loop: asyncio.AbstractEventLoop,
        on_receive: Callable[[bytes, bool], None],
        *,
        speed: float,
        link_path: Path | None,
    ) -> None:
        self._loop = loop
        self._on_receive = on_receive
        self._speed = speed
        self._byte_time = BITS_PER_BYTE / BAUD / speed
        self.faults = LinkFaults()
        self._rng = random.Random(0)
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.slave_name = os.ttyname(self._slave)
        self.link_path = link_path
        if link_path is not None:
            with contextlib.suppress(FileNotFoundError):
                link_path.unlink()
            link_path.symlink_to(self.slave_name)
        self._tx: queue.Queue[bytes | None] = queue.Queue()
        self._ring = bytearray()
        self._overrun = False
        self._lock = threading.Lock()
        self._stop_r, self._stop_w = os.pipe()
        self._threads = [
            threading.Thread(target=self._rx_loop, name="twin-rx", daemon=True),
            threading.Thread(target=self._tx_loop, name="twin-tx", daemon=True),
        ]

    @property
    def port(self) -> str:
        """The path a host opens: the symlink if one was made, else the pty slave."""
        return str(self.link_path) if self.link_path is not None else self.slave_name

    def start(self) -> None:
        """Start the I/O threads."""
        for t in self._threads:
            t.start()

    def close(self) -> None:
        """Stop the threads and close the pty."""
        os.write(self._stop_w, b"x")
        self._tx.put(None)
        for t in self._threads:
            t.join(timeout=2)
        for fd in (self._master, self._slave, self._stop_r, self._stop_w):
            with contextlib.suppress(OSError):
                os.close(fd)
        if self.link_path is not None:
            with contextlib.suppress(FileNotFoundError):
                self.link_path.unlink()

    def set_faults(self, **changes: float | bool | int) -> None:
        """Change some faults; ``seed`` reseeds the fault generator."""
        with self._lock:
            for key, value in changes.items():
                setattr(self.faults, key, value)
            if "seed" in changes:
                self._rng = random.Random(int(changes["seed"]))
            release = not self.faults.hang and bool(self._ring or self._overrun)
            if release:
                data, overrun = bytes(self._ring), self._overrun
                self._ring.clear()
                self._overrun = False
        if release:
            self._loop.call_soon_threadsafe(self._on_receive, data, overrun)

    def send(self, line: bytes) -> None:
        """Queue one device line for transmission (thread-safe, non-blocking)."""
        self._tx.put(line)

    def _apply_faults(self, data: bytes) -> bytes:
        f = self.faults
        if f.drop <= 0 and f.garble <= 0:
            return data
        out = bytearray()
        for b in data:
            if f.drop > 0 and self._rng.random() < f.drop:
                continue
            garbled = f.garble > 0 and self._rng.random() < f.garble
            out.append(b ^ (1 << self._rng.randrange(8)) if garbled else b)
        return bytes(out)

    def _rx_loop(self) -> None:
        wire_free = time.perf_counter()
        while True:
            ready, _, _ = select.select([self._master, self._stop_r], [], [])
            if self._stop_r in ready:
                return
            try:
                data = os.read(self._master, 4096)
            except OSError:  # slave side closed and reopened: keep serving
                time.sleep(0.01)
                continue
            if not data:
                continue
            # The last byte of the burst arrives one wire time per byte later.
            now = time.perf_counter()
            wire_free = max(now, wire_free) + len(data) * self._byte_time
            with self._lock:
                data = self._apply_faults(data)
                delay = self.faults.delay_ms * 1e-3 / self._speed
            wait = wire_free + delay - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            with self._lock:
                if self.faults.hang:
                    room = RX_RING_USABLE - len(self._ring)
                    self._ring += data[:room]
                    self._overrun |= len(data) > room
                    continue
            if data:
                self._loop.call_soon_threadsafe(self._on_receive, data, False)

    def _tx_loop(self) -> None:
        wire_free = time.perf_counter()
        while True:
            line = self._tx.get()
            if line is None:
                return
            with self._lock:
                data = self._apply_faults(line)
                delay = self.faults.delay_ms * 1e-3 / self._speed
            now = time.perf_counter()
            wire_free = max(now, wire_free) + len(data) * self._byte_time
            wait = wire_free + delay - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            with contextlib.suppress(OSError):  # a real UART sends into the void too
                os.write(self._master, data)
