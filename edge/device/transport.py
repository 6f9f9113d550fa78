"""Byte transports for the device client: a file descriptor on the asyncio loop.

``FdTransport`` reads with ``loop.add_reader`` and writes without blocking
(buffering what the kernel does not take, with ``loop.add_writer``); no
threads. ``open_serial`` opens a real port or a pty with pyserial at 250000
baud, 8N1, no flow control, HUPCL cleared and DTR held low, so that closing
and reopening does not reset a Mega (PROTOCOL.md 1). Linux still raises DTR
for a moment on every open, which is why the host also detects resets.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import os
import termios
from collections.abc import Callable

import serial

from edge.device.errors import DeviceDisconnected
from protocol.codec import BAUD

DataCallback = Callable[[bytes], None]
LostCallback = Callable[[str], None]


class FdTransport:
    """Non-blocking reads and writes of one fd, driven by the running event loop.

    Parameters
    ----------
    fd
        An open, readable and writable file descriptor (set non-blocking here).
    name
        What the port is called in messages (its path).
    close_fd
        Called once on ``close`` to release the fd (e.g. the pyserial object).
    """

    def __init__(self, fd: int, name: str, close_fd: Callable[[], None] | None = None) -> None:
        self.fd = fd
        self.name = name
        self._close_fd = close_fd if close_fd is not None else (lambda: os.close(fd))
        self._out = bytearray()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._on_data: DataCallback | None = None
        self._on_lost: LostCallback | None = None
        self._writing = False
        self.closed = False
        os.set_blocking(fd, False)

    def start(self, on_data: DataCallback, on_lost: LostCallback) -> None:
        """Begin delivering received bytes to ``on_data``; ``on_lost`` is called once on failure."""
        self._loop = asyncio.get_running_loop()
        self._on_data, self._on_lost = on_data, on_lost
        self._loop.add_reader(self.fd, self._readable)

    def write(self, data: bytes) -> None:
        """Queue ``data`` for sending; never blocks.

        Raises
        ------
        DeviceDisconnected
            If the transport is closed.
        """
        if self.closed:
            raise DeviceDisconnected(self.name, "transport closed")
        self._out += data
        if not self._writing:
            self._flush()

    @property
    def pending_output(self) -> int:
        """Bytes queued but not yet taken by the kernel."""
        return len(self._out)

    def _readable(self) -> None:
        try:
            data = os.read(self.fd, 4096)
        except BlockingIOError:
            return
        except OSError as exc:
            self._lost(f"read failed: {os.strerror(exc.errno or 0)}")
            return
        if not data:
            self._lost("end of file")
            return
        if self._on_data is not None:
            self._on_data(data)

    def _flush(self) -> None:
        while self._out:
            try:
                sent = os.write(self.fd, self._out)
            except BlockingIOError:
                sent = 0
            except OSError as exc:
                self._lost(f"write failed: {os.strerror(exc.errno or 0)}")
                return
            if sent == 0:
                break
            del self._out[:sent]
        if self._out and not self._writing and self._loop is not None:
            self._writing = True
            self._loop.add_writer(self.fd, self._writable)
        elif not self._out and self._writing and self._loop is not None:
            self._writing = False
            self._loop.remove_writer(self.fd)

    def _writable(self) -> None:
        self._flush()

    def _lost(self, reason: str) -> None:
        callback = self._on_lost
        self.close()
        if callback is not None:
            callback(reason)

    def close(self) -> None:
        """Stop reading and writing and release the fd (idempotent)."""
        if self.closed:
            return
        self.closed = True
        if self._loop is not None:
            self._loop.remove_reader(self.fd)
            if self._writing:
                self._loop.remove_writer(self.fd)
        self._on_data = self._on_lost = None
        with contextlib.suppress(OSError):
            self._close_fd()


def open_serial(port: str, *, baud: int = BAUD) -> FdTransport:
    """Open a serial port (or pty) for the device protocol.

    Raises
    ------
    DeviceDisconnected
        If the port cannot be opened (missing, busy, no permission).
    """
    ser = serial.Serial()
    ser.port = port
    ser.baudrate = baud
    ser.bytesize = serial.EIGHTBITS
    ser.parity = serial.PARITY_NONE
    ser.stopbits = serial.STOPBITS_ONE
    ser.xonxoff = ser.rtscts = ser.dsrdtr = False
    ser.exclusive = True
    ser.dtr = False  # applied by open(): held low so the Mega's reset capacitor sees no edge
    ser.rts = False
    try:
        ser.open()
    except (serial.SerialException, OSError) as exc:
        why = os.strerror(exc.errno) if isinstance(exc.errno, int) else str(exc)
        raise DeviceDisconnected(port, f"cannot open: {why}") from None
    fd = ser.fileno()
    try:
        attrs = termios.tcgetattr(fd)
        attrs[2] &= ~termios.HUPCL  # no DTR drop on close, so the next open does not reset
        termios.tcsetattr(fd, termios.TCSANOW, attrs)
    except termios.error as exc:
        if exc.args and exc.args[0] not in (errno.EINVAL, errno.ENOTTY):
            ser.close()
            raise DeviceDisconnected(port, f"cannot configure: {exc}") from None
    return FdTransport(fd, port, close_fd=ser.close)
