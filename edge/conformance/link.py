"""A byte-exact asyncio serial link for the conformance suite.

The suite must send what no well-behaved client sends (garbled, over-long and
unknown lines, real-time bytes in the middle of a line) and must see every
device line with its arrival time, so it talks to the port itself: the port is
opened with pyserial (250000 baud, raw, HUPCL off so that opening does not
reset a real Mega through DTR) and read with the event loop's reader.
Requests use the codec's ``encode_request``; device lines are decoded with
``parse_device_line``.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import termios
import time
from collections.abc import Callable
from dataclasses import dataclass

import serial

from protocol.codec import (
    BAUD,
    DeviceLineError,
    DeviceStreamSplitter,
    encode_request,
    next_request_id,
    parse_device_line,
)
from protocol.messages import DeviceMessage, Keepalive, Reply


class LinkError(Exception):
    """The device did not answer as the protocol requires (timeout, bad line)."""


@dataclass(frozen=True)
class Received:
    """One device line as received: the raw bytes, the decoded message (or None), arrival time."""

    raw: bytes
    msg: DeviceMessage | None
    at: float  # time.monotonic() on arrival


class RawLink:
    """The suite's connection to a device under test.

    Every received line is appended to ``log``; ``bad_lines`` holds the lines
    that failed to decode (a conformance failure by themselves).
    """

    def __init__(self, port: str) -> None:
        self.port = port
        self._serial: serial.Serial | None = None
        self._fd = -1
        self._written = False
        self._first_line = True
        self._splitter = DeviceStreamSplitter()
        self.log: list[Received] = []
        self.bad_lines: list[bytes] = []
        self._changed = asyncio.Event()
        self._next_id = 0

    async def open(self) -> None:
        """Open the port without toggling DTR, and start reading."""
        ser = serial.Serial()
        ser.port = self.port
        ser.baudrate = BAUD
        ser.timeout = 0
        ser.dsrdtr = False
        ser.rtscts = False
        ser.dtr = False  # keep the Mega's auto-reset line quiet where the driver allows
        ser.open()
        assert ser.fd is not None
        self._fd = ser.fd
        with contextlib.suppress(termios.error):
            attrs = termios.tcgetattr(self._fd)
            attrs[2] &= ~termios.HUPCL
            termios.tcsetattr(self._fd, termios.TCSANOW, attrs)
        self._serial = ser
        asyncio.get_running_loop().add_reader(self._fd, self._on_readable)

    async def close(self) -> None:
        """Stop reading and close the port."""
        if self._serial is not None:
            with contextlib.suppress(Exception):
                asyncio.get_running_loop().remove_reader(self._fd)
            self._serial.close()
            self._serial = None

    def _on_readable(self) -> None:
        assert self._serial is not None
        try:
            data = os.read(self._fd, 4096)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            return
        now = time.monotonic()
        for line in self._splitter.feed(data):
            try:
                msg: DeviceMessage | None = parse_device_line(line)
            except DeviceLineError:
                msg = None
                # Opening the port flushes its input, which may cut the line then
                # in flight: junk before our first byte, or a fragment ending at the
                # first LF after opening, is not the device's fault.
                if self._written and not self._first_line:
                    self.bad_lines.append(line)
            self._first_line = False
            self.log.append(Received(line, msg, now))
        self._changed.set()

    def write(self, data: bytes) -> None:
        """Send raw bytes (a line with its LF, or real-time bytes)."""
        assert self._serial is not None, "open the link first"
        self._written = True
        view = memoryview(data)
        while view:
            try:
                n = os.write(self._fd, view)
            except BlockingIOError:
                time.sleep(0.0005)
                continue
            view = view[n:]

    def new_id(self) -> int:
        """A fresh request id (incrementing, wrapping 65535 → 1)."""
        self._next_id = next_request_id(self._next_id)
        return self._next_id

    def mark(self) -> int:
        """Position in ``log``, to look only at what arrives after it."""
        return len(self.log)

    async def wait_for(
        self, pred: Callable[[DeviceMessage], bool], *, since: int, timeout: float
    ) -> DeviceMessage:
        """Wait for the first message after ``since`` that satisfies ``pred``."""
        deadline = time.monotonic() + timeout
        i = since
        while True:
            while i < len(self.log):
                msg = self.log[i].msg
                i += 1
                if msg is not None and pred(msg):
                    return msg
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise LinkError(f"timed out after {timeout:.2f} s waiting on {self.port}")
            self._changed.clear()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._changed.wait(), remaining)

    def messages(self, since: int, until: int | None = None) -> list[DeviceMessage]:
        """Decoded messages received between two marks."""
        return [r.msg for r in self.log[since:until] if r.msg is not None]

    async def request(
        self, verb: str, *args: str, id: int | None = None, timeout: float = 2.0, crc: bool = True
    ) -> Reply:
        """Send one request and wait for its final reply (keepalives extend ``timeout``)."""
        rid = self.new_id() if id is None else id
        since = self.mark()
        self.write(encode_request(rid, verb, *args, crc=crc))
        return await self.final_reply(rid, since=since, timeout=timeout)

    async def final_reply(self, rid: int, *, since: int, timeout: float) -> Reply:
        """Wait for the ``ok``/``err`` of request ``rid``; its keepalives restart ``timeout``."""
        i = since
        while True:
            msg = await self.wait_for(
                lambda m: (
                    (isinstance(m, Reply) and m.id == rid)
                    or (isinstance(m, Keepalive) and m.id == rid)
                ),
                since=i,
                timeout=timeout,
            )
            i = self._index_after(msg, i)
            if isinstance(msg, Reply):
                return msg

    def _index_after(self, msg: DeviceMessage, start: int) -> int:
        for j in range(start, len(self.log)):
            if self.log[j].msg is msg:
                return j + 1
        return len(self.log)

    async def quiet(self, seconds: float) -> list[DeviceMessage]:
        """Wait ``seconds`` and return what arrived meanwhile."""
        since = self.mark()
        await asyncio.sleep(seconds)
        return self.messages(since)
