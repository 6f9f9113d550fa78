"""A small SIMULATED controller on a real pty, built on the protocol codec.

It answers like the firmware where the device client needs it (ids, retry
cache, keepalives, real-time bytes, events) and injects exact faults (drop
the next reply, answer ``err N0 E1``, hang, garbage, boot). It has no motion
or light model: for those the tests use the Python twin.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
from collections import Counter

from protocol.codec import (
    REALTIME_HOLD,
    REALTIME_RESUME,
    REALTIME_STATUS,
    REALTIME_STOP,
    HostLine,
    HostStreamSplitter,
    LineError,
    OverlongLine,
    RealtimeByte,
    encode_device_message,
    parse_host_line,
)
from protocol.commands import is_long
from protocol.messages import Alarm, DeviceMessage, Event, Keepalive, Reply, Request, Status

CMDS = "HELLO,PING,STATUS,HOME,MOVE,POL,LED,PROJ,SHUT,TRIG,DIST,SEQ,CFG,HB,CLEAR,STOP"


class FakeDevice:
    """SIMULATED device on the master side of a pty; the client opens ``port``."""

    def __init__(self, *, boot: int = 7, proto: str = "1", long_s: float = 0.2) -> None:
        self.boot, self.proto, self.long_s = boot, proto, long_s
        self.ka_interval_s = 0.05
        self.drop_replies = 0  # final replies to drop (they are still remembered)
        self.garble_lines = 0  # lines to answer with err N0 E1 without running them
        self.hang = False  # ignore all input
        self.mute_realtime = False  # do not answer real-time bytes
        self.fail_with = 0  # answer every valid request with this E-code
        self.lines: list[bytes] = []
        self.realtime: list[bytes] = []
        self.received = bytearray()
        self.executed: Counter[str] = Counter()
        self._seq = 0
        self._t_us = 1_000_000
        self._last: tuple[int, bytes] | None = None
        self._running: tuple[Request, asyncio.Task[None]] | None = None
        self._splitter = HostStreamSplitter()
        self.master, self._slave = os.openpty()
        self.port = os.ttyname(self._slave)
        self._loop: asyncio.AbstractEventLoop | None = None

    async def __aenter__(self) -> FakeDevice:
        self._loop = asyncio.get_running_loop()
        os.set_blocking(self.master, False)
        self._loop.add_reader(self.master, self._readable)
        return self

    async def __aexit__(self, *exc: object) -> None:
        if self._running is not None:
            self._running[1].cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._running[1]
        self.unplug()
        with contextlib.suppress(OSError):
            os.close(self._slave)

    def unplug(self) -> None:
        """Close the master side, as if the USB cable were pulled."""
        if self._loop is not None and self.master >= 0:
            self._loop.remove_reader(self.master)
            os.close(self.master)
            self.master = -1

    # ------------------------------------------------------------ output

    def now_us(self) -> int:
        self._t_us += 1000
        return self._t_us

    def send(self, msg: DeviceMessage) -> bytes:
        line = encode_device_message(msg)
        self.write(line)
        return line

    def write(self, data: bytes) -> None:
        if self.master >= 0:
            os.write(self.master, data)

    def event(self, name: str, **fields: object) -> None:
        self._seq = self._seq % 65535 + 1
        self.send(Event(self._seq, self.now_us(), name, {k: str(v) for k, v in fields.items()}))

    def alarm(self, code: int, **fields: object) -> None:
        self._seq = self._seq % 65535 + 1
        self.send(Alarm(self._seq, self.now_us(), code, {k: str(v) for k, v in fields.items()}))

    def skip_sequence(self, n: int) -> None:
        """Pretend ``n`` events were lost on the wire."""
        self._seq += n

    def reboot(self, *, reset: str = "EXT") -> None:
        """Restart: new boot counter, empty retry cache, BOOT event with seq 1."""
        if self._running is not None:
            self._running[1].cancel()
            self._running = None
        self.boot += 1
        self._seq = 0
        self._last = None
        self.event("BOOT", boot=self.boot, reset=reset)

    def _final(self, reply: Reply) -> None:
        line = encode_device_message(reply)
        if reply.id:
            self._last = (reply.id, line)
        if self.drop_replies > 0:
            self.drop_replies -= 1
            return
        self.write(line)

    # ------------------------------------------------------------ input

    def _readable(self) -> None:
        try:
            data = os.read(self.master, 4096)
        except OSError:  # the client closed its side
            return
        self.received += data
        if self.hang:
            return
        for item in self._splitter.feed(data):
            if isinstance(item, RealtimeByte):
                self.realtime.append(item.byte)
                self._realtime(item.byte)
            elif isinstance(item, OverlongLine):
                self.send(Reply("err", 0, 2))
            elif isinstance(item, HostLine):
                self.lines.append(item.line)
                self._line(item.line)

    def _realtime(self, byte: bytes) -> None:
        if byte == REALTIME_STOP:
            if self._running is not None:
                req, task = self._running
                task.cancel()
                self._running = None
                self._final(Reply("err", req.id, 12))
            return
        if self.mute_realtime:
            return
        if byte == REALTIME_STATUS:
            self.send(Status(self.now_us(), {"state": "MOVING" if self._running else "IDLE"}))
        elif byte == REALTIME_HOLD:
            self.event("HOLD")
        elif byte == REALTIME_RESUME:
            self.event("RESUME")

    def _line(self, line: bytes) -> None:
        if self.garble_lines > 0:
            self.garble_lines -= 1
            self.send(Reply("err", 0, 1))
            return
        try:
            req = parse_host_line(line)
        except LineError as exc:
            self._final(Reply("err", exc.id, exc.code))
            return
        if self._running is not None:
            running = self._running[0]
            if req.id and req.id == running.id:
                self.send(Keepalive(req.id, self.now_us(), {"state": "MOVING"}))
            else:
                self.send(Reply("err", req.id, 8))
            return
        if req.id and self._last is not None and self._last[0] == req.id:
            self.write(self._last[1])  # retry cache: same reply, not run again
            return
        self.executed[" ".join((req.verb, *req.args))] += 1
        if self.fail_with:
            self._final(Reply("err", req.id, self.fail_with))
            return
        if is_long(req.verb, req.args):
            task = asyncio.get_running_loop().create_task(self._run_long(req))
            self._running = (req, task)
            return
        self._final(self._answer(req))

    def _answer(self, req: Request) -> Reply:
        if req.verb == "HELLO":
            fields = {
                "fw": "0.1.0", "proto": self.proto, "build": "FAKE", "boot": str(self.boot),
                "reset": "POR", "board": "FAKE", "caps": "XY,POL,LED", "cmds": CMDS,
            }  # fmt: skip
            return Reply("ok", req.id, 0, fields)
        if req.verb == "LED":
            value = req.arg("L") or "0"
            return Reply("ok", req.id, 0, {"led": value})
        return Reply("ok", req.id, 0, {})

    async def _run_long(self, req: Request) -> None:
        loop = asyncio.get_running_loop()
        end = loop.time() + self.long_s
        while loop.time() < end:
            await asyncio.sleep(min(self.ka_interval_s, max(end - loop.time(), 0)))
            if loop.time() < end:
                self.send(Keepalive(req.id, self.now_us(), {"state": "MOVING"}))
        self._running = None
        self._final(Reply("ok", req.id, 0, {"x": "0", "y": "0"}))


async def wait_until(condition: object, timeout: float = 5.0) -> None:
    """Poll ``condition()`` until it is true; fail the test after ``timeout`` seconds."""
    assert callable(condition)
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout
    while not condition():
        if loop.time() > end:
            raise AssertionError(f"condition not met within {timeout} s")
        await asyncio.sleep(0.005)
