"""Serial terminal for ``testprog`` (the harness's own AVR program) over the pty."""

from __future__ import annotations

import re
import time

import serial

from edge.emulator.simavr_device import SimavrDevice

BAUD = 250_000


class Terminal:
    """Line-oriented serial client of ``testprog``: send a command, read its reply."""

    def __init__(self, port: str) -> None:
        self.ser = serial.Serial(port, BAUD, timeout=0.05)
        self._buf = b""

    def close(self) -> None:
        self.ser.close()

    def read_line(self, timeout: float = 10.0) -> str:
        """The next complete line (without LF)."""
        deadline = time.monotonic() + timeout
        while b"\n" not in self._buf:
            if time.monotonic() > deadline:
                raise TimeoutError(f"no line from the device; got {self._buf!r}")
            self._buf += self.ser.read(self.ser.in_waiting or 1)
        line, _, self._buf = self._buf.partition(b"\n")
        return line.decode()

    def wait_for(self, pattern: str, timeout: float = 10.0) -> re.Match[str]:
        """Read lines until one matches ``pattern``; return the match."""
        deadline = time.monotonic() + timeout
        while True:
            line = self.read_line(max(0.0, deadline - time.monotonic()))
            m = re.search(pattern, line)
            if m:
                return m

    def command(self, line: str, timeout: float = 10.0) -> str:
        """Send one command; check the echo; return its ``ok``/``err`` reply line."""
        self.ser.write(line.encode() + b"\n")
        echo = self.wait_for(r"^> ", timeout)
        assert echo.string == f"> {line}", echo.string
        reply = self.wait_for(r"^(ok|err)", timeout)
        return reply.string

    def inputs(self) -> dict[str, int]:
        """The testprog's ``I`` report: input pin levels and ADC readings."""
        reply = self.command("I")
        return {k: int(v) for k, v in re.findall(r"(\w+)=(\d+)", reply)}


def open_terminal(dev: SimavrDevice) -> Terminal:
    """Open the device's pty and sync on a fresh prompt (pyserial flushes on open)."""
    term = Terminal(dev.port)
    term.command("I")  # the boot line may have been flushed; sync on a reply
    return term
