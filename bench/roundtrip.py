"""Command round-trip latency (PING) on both emulated devices, against the wire floor.

For each device: N sequential ``PING`` requests (stop-and-wait, new id each,
CRC on), timing from the write of the request to the arrival of the reply's
LF. The baseline measured in the same run is the wire-time floor at 250000
baud: (request bytes + reply bytes) × 10 bits / 250000 bit/s. Target: median
and p99 ≤ 2 × floor. Both devices are SIMULATED at speed 1 (real time).

Run: ``.venv/bin/python bench/roundtrip.py [--n 2000] [--only twin|simavr]``
"""

from __future__ import annotations

import argparse
import os
import select
import statistics
import termios
import time
import tty
from contextlib import AbstractContextManager

from edge.emulator.simavr_device import SimavrDevice, SimavrNotBuiltError
from edge.emulator.twin import TwinDevice
from protocol.codec import BAUD, encode_request

BITS_PER_BYTE = 10


def _open_raw(port: str) -> int:
    fd = os.open(port, os.O_RDWR | os.O_NOCTTY)
    tty.setraw(fd)
    attrs = termios.tcgetattr(fd)
    attrs[2] &= ~termios.HUPCL
    attrs[4] = attrs[5] = termios.B230400  # speed bits are ignored by a pty
    termios.tcsetattr(fd, termios.TCSANOW, attrs)
    return fd


def _read_line(fd: int, buf: bytearray, timeout: float) -> bytes:
    deadline = time.perf_counter() + timeout
    while b"\n" not in buf:
        left = deadline - time.perf_counter()
        if left <= 0 or not select.select([fd], [], [], left)[0]:
            raise TimeoutError("no reply")
        buf += os.read(fd, 4096)
    line, _, rest = bytes(buf).partition(b"\n")
    buf[:] = rest
    return line + b"\n"


def measure(port: str, n: int) -> tuple[list[float], int, int]:
    """Round-trip times (s) of ``n`` PINGs and the byte counts of one exchange."""
    fd = _open_raw(port)
    buf = bytearray()
    try:
        os.write(fd, b"\x18\n")
        time.sleep(0.2)
        termios.tcflush(fd, termios.TCIFLUSH)
        times: list[float] = []
        req_len = rep_len = 0
        for i in range(n + 20):
            line = encode_request(1 + i % 65000, "PING")
            t0 = time.perf_counter()
            os.write(fd, line)
            while True:
                reply = _read_line(fd, buf, 2.0)
                if reply.startswith((b"ok", b"err")):
                    break
            dt = time.perf_counter() - t0
            if i >= 20:  # warm-up
                times.append(dt)
                req_len, rep_len = len(line), len(reply)
        return times, req_len, rep_len
    finally:
        os.close(fd)


def report(name: str, times: list[float], req_len: int, rep_len: int) -> None:
    """Print median, p99 and their ratios to the wire floor."""
    floor = (req_len + rep_len) * BITS_PER_BYTE / BAUD
    times.sort()
    med = statistics.median(times)
    p99 = times[int(0.99 * (len(times) - 1))]
    verdict = {True: "met", False: "NOT met"}
    print(
        f"{name:7s} n={len(times)}  request {req_len} B + reply {rep_len} B  "
        f"wire floor {floor * 1e3:.3f} ms (baseline)\n"
        f"        median {med * 1e3:.3f} ms = {med / floor:.2f}× floor   "
        f"p99 {p99 * 1e3:.3f} ms = {p99 / floor:.2f}× floor   "
        f"target ≤ 2×: median {verdict[med <= 2 * floor]}, p99 {verdict[p99 <= 2 * floor]}"
    )


def main() -> None:
    """Run the benchmark on the twin and on the firmware in simavr."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--only", choices=("twin", "simavr"))
    args = ap.parse_args()
    devices: list[tuple[str, AbstractContextManager[TwinDevice | SimavrDevice]]] = []
    if args.only in (None, "twin"):
        devices.append(("twin", TwinDevice(speed=1.0)))
    if args.only in (None, "simavr"):
        devices.append(("simavr", SimavrDevice(speed=1.0)))
    print("PING round trip, SIMULATED devices at speed 1")
    for name, dev in devices:
        try:
            with dev as d:
                times, a, b = measure(d.port, args.n)
        except SimavrNotBuiltError as exc:
            print(f"{name:7s} skipped: {exc}")
            continue
        report(name, times, a, b)


if __name__ == "__main__":
    main()
