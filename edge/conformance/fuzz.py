"""Line fuzzing against a running device, with stop-and-wait and a final probe set.

Lines are random byte strings and mutations (byte flips, insertions,
deletions, truncation, duplication of tokens, real-time bytes dropped in) of
valid requests, each ended by LF and sent back-to-back respecting
stop-and-wait: the next line leaves when the previous one's final reply has
arrived. Every framing verdict the device gives (E1, E2, E4, and the table
verdicts E3, E5–E7) is compared with the codec's, which the conformance
vectors pin to the firmware's parser. Requests that would run for seconds or
change what the fuzz relies on (HOME, SEQ RUN, CFG writes, HB arming) are
replaced before sending; a real device would execute them correctly, but the
run would then measure motion rather than the parser.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field

from edge.conformance.dut import CheckFailedError, DeviceUnderTest, expect
from edge.conformance.link import LinkError
from protocol.codec import (
    REALTIME_BYTES,
    REALTIME_RESUME,
    REALTIME_STOP,
    HostLine,
    HostStreamSplitter,
    LineError,
    OverlongLine,
    encode_request,
    parse_host_line,
)
from protocol.commands import COMMANDS
from protocol.messages import Reply

SEED_LINES: tuple[tuple[str, ...], ...] = (
    ("HELLO",), ("PING",), ("STATUS",), ("MOVE", "X=150000", "Y=80000"), ("MOVE", "X=-5"),
    ("POL", "A=45.5"), ("LED", "L=128"), ("LED", "L=0"), ("PROJ", "ON=1"), ("PROJ", "ON=0"),
    ("SHUT", "C=4", "D=2"), ("TRIG", "C=7", "D=1"), ("DIST",), ("SEQ", "CLR"),
    ("SEQ", "WAIT", "D=1"), ("SEQ", "SHUT", "C=1", "D=3"), ("CFG", "K=VMAX"),
    ("CFG", "K=SETTLE"), ("HB", "T=0"), ("CLEAR",), ("STOP",),
)  # fmt: skip
ALPHABET = b"ABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789=_,.- *\r"


@dataclass
class FuzzReport:
    """What a fuzz run sent and saw."""

    lines: int = 0
    replies: int = 0
    verdict_checked: int = 0
    by_code: dict[int, int] = field(default_factory=dict)


def _mutate(rng: random.Random, line: bytes) -> bytes:
    data = bytearray(line)
    for _ in range(rng.randint(1, 3)):
        what = rng.random()
        pos = rng.randrange(len(data) + 1)
        if what < 0.25 and data:
            data[min(pos, len(data) - 1)] ^= 1 << rng.randrange(8)
        elif what < 0.45:
            data.insert(pos, rng.choice(ALPHABET))
        elif what < 0.6 and data:
            del data[min(pos, len(data) - 1)]
        elif what < 0.7:
            data = data[:pos]
        elif what < 0.8:
            data += b" " + bytes(rng.choice(ALPHABET) for _ in range(rng.randint(1, 30)))
        elif what < 0.9:
            data.insert(pos, rng.choice(sorted(REALTIME_BYTES - {REALTIME_STOP[0]})))
        else:
            data = data.lower()
    return bytes(b for b in data if b != 0x0A)


def fuzz_line(rng: random.Random, rid: int) -> bytes:
    """One fuzz line (without LF)."""
    kind = rng.random()
    if kind < 0.15:
        return bytes(rng.randrange(1, 256) for _ in range(rng.randint(0, 64))).replace(b"\n", b"")
    seed = rng.choice(SEED_LINES)
    if kind < 0.3:
        verb = rng.choice(list(COMMANDS))
        seed = (verb, *seed[1:])
    try:
        valid = encode_request(rid, *seed, crc=rng.random() < 0.8)[:-1]
    except ValueError:
        valid = f"N{rid} PING".encode()
    return valid if kind < 0.4 else _mutate(rng, valid)


def _too_slow(line: bytes) -> bool:
    """True for requests the fuzz does not let run (see module docstring)."""
    try:
        req = parse_host_line(line.replace(b"\r", b""))
    except LineError:
        return False
    if req.verb == "HOME" or (req.verb == "SEQ" and req.op == "RUN"):
        return True
    if req.verb == "CFG" and req.arg("V") is not None:
        return True
    if req.verb == "HB" and req.arg("T") != "0":
        return True
    if req.verb in ("SHUT", "TRIG") and int(req.arg("D") or "100") > 5:
        return True
    return req.verb in {"MOVE", "POL"}


async def run_fuzz(dut: DeviceUnderTest, *, lines: int, seed: int) -> FuzzReport:
    """Send ``lines`` fuzz lines with stop-and-wait, then run the probes."""
    rng = random.Random(seed)
    report = FuzzReport()
    mirror = HostStreamSplitter()  # what the device's splitter makes of our bytes
    await dut.ok("SEQ", "CLR")
    last: Reply | None = None
    while report.lines < lines:
        rid = dut.link.new_id()
        line = fuzz_line(rng, rid)
        expected = [i for i in mirror.feed(line + b"\n") if not hasattr(i, "byte")]
        if expected and isinstance(expected[0], HostLine) and _too_slow(expected[0].line):
            continue
        since = dut.link.mark()
        dut.link.write(line + b"\n")
        report.lines += 1
        if not expected:
            continue  # nothing but real-time bytes, CRs or spaces: no final reply is due
        try:
            reply = await dut.link.wait_for(
                lambda m: isinstance(m, Reply), since=since, timeout=dut.timeout(0.2)
            )
        except LinkError as exc:
            raise CheckFailedError(f"no reply to fuzz line {report.lines}: {line!r}") from exc
        assert isinstance(reply, Reply)
        report.replies += 1
        report.by_code[reply.code] = report.by_code.get(reply.code, 0) + 1
        item = expected[0]
        want = 2 if isinstance(item, OverlongLine) else _verdict(item)
        replayed = reply == last  # a mutated id that hit the retry memory
        last = reply
        if want is not None and not replayed:
            report.verdict_checked += 1
            expect(reply.kind == "err" and reply.code == want, f"{line!r}: {reply}, want E{want}")
        if b"!" in line:
            dut.link.write(REALTIME_RESUME)
    await probe_sane(dut)
    return report


def _verdict(item: HostLine | OverlongLine) -> int | None:
    if isinstance(item, OverlongLine):
        return 2
    try:
        parse_host_line(item.line)
    except LineError as exc:
        return exc.code
    return None


async def probe_sane(dut: DeviceUnderTest) -> None:
    """The fixed probes after a fuzz run: the device answers and is in a sane state."""
    dut.link.write(REALTIME_STOP + REALTIME_RESUME + b"\n")
    await dut.link.quiet(dut.real(0.05) + 0.05)
    hello = await dut.ok("HELLO")
    expect(hello.fields.get("proto") == "1", f"HELLO after fuzz {hello}")
    await dut.ok("PING")
    await dut.ok("LED", "L=0")
    await dut.ok("PROJ", "ON=0")
    st = await dut.status()
    expect(st["state"] in ("IDLE", "ALARM"), f"state after fuzz {st}")
    expect(st["led"] == "0" and st["proj"] == "0" and st["cam"] == "0", f"lights after fuzz {st}")
    r = await dut.request("FLY")
    expect(r.kind == "err" and r.code == 3, f"unknown verb after fuzz gave {r}")
    if dut.rig is not None:
        expect(not dut.rig.lights().on_now(), "a light is on after the fuzz run")
