"""Conformance checks: handshake, motion, limits, line errors, retries, busy, reset.

Each check is ``async def check_x(dut) -> None``: it raises ``CheckFailedError``
when the device is out of spec and ``CheckSkippedError`` when it needs an emulated
rig that a real board does not have. The same assertions run on every device.
"""

from __future__ import annotations

import re

from edge.conformance.dut import DeviceUnderTest, ensure_homed, expect
from protocol.codec import MAX_HOST_LINE, PROTOCOL_VERSION, REALTIME_STATUS, encode_request
from protocol.commands import COMMANDS, STATUS_FIELDS
from protocol.messages import Alarm, Event, Keepalive, Reply, Status

STEPS_PER_UM = 80 / 1000
HELLO_FIELDS = ("fw", "proto", "build", "boot", "reset", "board", "caps", "cmds")
RESET_CAUSES = {"POR", "EXT", "BOR", "WDT", "JTAG", "UNK"}


async def check_handshake(dut: DeviceUnderTest) -> None:
    """HELLO gives every field; the protocol version and command table are ours."""
    r = await dut.ok("HELLO")
    for key in HELLO_FIELDS:
        expect(key in r.fields, f"HELLO reply lacks {key}=")
    expect(r.fields["proto"] == str(PROTOCOL_VERSION), f"proto={r.fields['proto']}")
    expect(re.fullmatch(r"\d+\.\d+\.\d+", r.fields["fw"]) is not None, "fw is not semver")
    expect(r.fields["boot"].isdigit() and int(r.fields["boot"]) >= 1, "boot is not a counter")
    expect(r.fields["reset"] in RESET_CAUSES, f"reset={r.fields['reset']}")
    expect(r.fields["cmds"].split(",") == list(COMMANDS), f"cmds={r.fields['cmds']}")
    for cap in ("XY", "POL", "LED", "PROJ", "CAM3", "HB"):
        expect(cap in r.fields["caps"].split(","), f"caps lacks {cap}")


async def check_status_fields(dut: DeviceUnderTest) -> None:
    """STATUS and the real-time ``?`` carry the same section-8 fields."""
    fields = await dut.status()
    for key in ("t", *STATUS_FIELDS):
        expect(key in fields, f"STATUS lacks {key}=")
    since = dut.link.mark()
    dut.link.write(REALTIME_STATUS)
    st = await dut.link.wait_for(lambda m: isinstance(m, Status), since=since, timeout=1.0)
    assert isinstance(st, Status)
    for key in STATUS_FIELDS:
        expect(key in st.fields, f"st lacks {key}=")
    expect(st.fields["state"] == fields["state"], "st and STATUS disagree on state")


async def check_homing(dut: DeviceUnderTest) -> None:
    """HOME reaches the switches and the index; the carriage is at 0 afterwards."""
    r = await dut.request("HOME", sim_timeout=2.0)
    expect(r.ok, f"HOME failed with E{r.code}")
    expect(r.fields == {"x": "0", "y": "0", "pol": "0", "homed": "XYP"}, f"HOME reply {r}")
    if dut.rig is not None:
        c = dut.rig.carriage()
        expect(abs(c.x_um) <= 12.5 and abs(c.y_um) <= 12.5, f"carriage after HOME: {c}")
        off = (c.pol_deg + 180.0) % 360.0 - 180.0
        expect(abs(off) <= 0.1 + 1e-6, f"polarizer {c.pol_deg}° after HOME, not at the index")


async def check_move_steps(dut: DeviceUnderTest) -> None:
    """MOVE emits exactly the step pulses its targets need, in the right direction."""
    rig = dut.need_rig()
    await ensure_homed(dut)
    await dut.ok("MOVE", "X=0", "Y=0", sim_timeout=12.0)
    for x, y in ((15_000, 8_000), (10_000, 21_250), (10_000, 21_250), (0, 0)):
        before = rig.steps()
        cur = await dut.status()
        r = await dut.ok("MOVE", f"X={x}", f"Y={y}", sim_timeout=12.0)
        expect(r.fields == {"x": str(x), "y": str(y)}, f"MOVE reply {r.fields}")
        after = rig.steps()
        for axis, target, was in (("x", x, cur["x"]), ("y", y, cur["y"])):
            want = round((target - int(was)) * STEPS_PER_UM)
            b, a = getattr(before, axis), getattr(after, axis)
            pos, neg = a.pos - b.pos, a.neg - b.neg
            expect(pos - neg == want, f"{axis}: {pos - neg} net steps, want {want}")
            expect(min(pos, neg) == 0, f"{axis}: pulses in both directions ({pos}/{neg})")
        c = rig.carriage()
        expect(abs(c.x_um - x) < 12.5 and abs(c.y_um - y) < 12.5, f"carriage {c} for {x},{y}")


async def check_soft_limits(dut: DeviceUnderTest) -> None:
    """Targets outside the soft limits fail with E11 before anything moves."""
    await ensure_homed(dut)
    before_status = await dut.status()
    before_steps = dut.rig.steps() if dut.rig else None
    for args in (("X=1300001",), ("Y=-1",), ("X=-12", "Y=5000")):
        r = await dut.request("MOVE", *args)
        expect(r.kind == "err" and r.code == 11, f"MOVE {' '.join(args)} gave {r}")
    await dut.ok("CFG", "K=SOFT_X", "V=500000")
    r = await dut.request("MOVE", "X=500001")
    expect(r.kind == "err" and r.code == 11, f"MOVE beyond CFG soft_x gave {r}")
    await dut.ok("CFG", "K=SOFT_X", "V=1300000")
    after_status = await dut.status()
    for key in ("x", "y", "state", "homed"):
        expect(after_status[key] == before_status[key], f"{key} changed by a refused MOVE")
    if dut.rig is not None:
        expect(dut.rig.steps() == before_steps, "a refused MOVE emitted step pulses")


BAD_LINES: tuple[tuple[str, bytes, int, bool], ...] = (
    # name, line with LF, E-code, id trusted
    ("bad CRC", b"N7001 PING*0000\n", 1, False),
    ("over-long", b"N7002 MOVE X=1 " + b"Y" * 60 + b"\n", 2, False),
    ("unknown verb", encode_request(7003, "FLY"), 3, True),
    ("malformed", b"N7004 MOVE X==1\n", 4, False),
    ("missing argument", encode_request(7005, "LED"), 5, True),
    ("bad value", encode_request(7006, "LED", "L=256"), 6, True),
    ("unknown argument", encode_request(7007, "LED", "Q=1"), 7, True),
)


async def check_bad_lines(dut: DeviceUnderTest) -> None:
    """Garbled, over-long and unknown lines get the right error and change nothing."""
    assert len(BAD_LINES[1][1]) > MAX_HOST_LINE
    before = await dut.status()
    before_steps = dut.rig.steps() if dut.rig else None
    for name, line, code, trusted in BAD_LINES:
        since = dut.link.mark()
        dut.link.write(line)
        rid = int(line.split(b" ")[0][1:]) if trusted else 0
        r = await dut.link.final_reply(rid, since=since, timeout=dut.timeout(0.1))
        expect(r.kind == "err" and r.code == code, f"{name}: got {r}, want E{code}")
        others = [m for m in dut.link.messages(since) if m is not r]
        expect(not others, f"{name}: the device also sent {others}")
    after = await dut.status()
    for key in STATUS_FIELDS:
        expect(after[key] == before[key], f"{key} changed after bad lines")
    if dut.rig is not None:
        expect(dut.rig.steps() == before_steps, "bad lines moved a motor")


async def check_retry_cache(dut: DeviceUnderTest) -> None:
    """A retransmitted id gets the stored reply verbatim and does not run again."""
    await ensure_homed(dut)
    rid = dut.link.new_id()
    since = dut.link.mark()
    line = encode_request(rid, "MOVE", "X=2500", "Y=1250")
    dut.link.write(line)
    first = await dut.link.final_reply(rid, since=since, timeout=dut.timeout(3.0))
    expect(first.ok, f"MOVE failed: {first}")
    raw_first = next(r.raw for r in dut.link.log[since:] if r.msg == first)
    steps = dut.rig.steps() if dut.rig else None
    since = dut.link.mark()
    dut.link.write(line)
    again = await dut.link.final_reply(rid, since=since, timeout=dut.timeout(0.1))
    raw_again = next(r.raw for r in dut.link.log[since:] if r.msg == again)
    expect(raw_again == raw_first, f"retry reply {raw_again!r} differs from {raw_first!r}")
    expect(
        not [m for m in dut.link.messages(since) if isinstance(m, Keepalive)],
        "retry of a finished MOVE sent keepalives (ran again?)",
    )
    if dut.rig is not None:
        expect(dut.rig.steps() == steps, "retry of a finished MOVE moved the motors again")
    # An exposure: its retry must not open the shutter again.
    rid = dut.link.new_id()
    line = encode_request(rid, "SHUT", "C=1", "D=5")
    since = dut.link.mark()
    dut.link.write(line)
    first = await dut.link.final_reply(rid, since=since, timeout=dut.timeout(0.1))
    expect(first.ok, f"SHUT failed: {first}")
    n_log = len(dut.rig.lights().intervals) if dut.rig else 0
    since = dut.link.mark()
    dut.link.write(line)
    again = await dut.link.final_reply(rid, since=since, timeout=1.0)
    expect(again == first, f"retried SHUT gave {again}, first {first}")
    shut_events = [m for m in dut.link.messages(since) if isinstance(m, Event)]
    expect(not shut_events, f"retried SHUT sent {shut_events}")
    if dut.rig is not None:
        expect(len(dut.rig.lights().intervals) == n_log, "retried SHUT opened a shutter")


async def check_busy(dut: DeviceUnderTest) -> None:
    """While a long request runs, other lines get E8 and its own id gets a keepalive."""
    await ensure_homed(dut)
    await dut.ok("MOVE", "X=0", "Y=0", sim_timeout=12.0)
    rid = dut.link.new_id()
    line = encode_request(rid, "MOVE", "X=90000")
    since = dut.link.mark()
    dut.link.write(line)
    await dut.sleep(0.1)
    r = await dut.request("PING")
    expect(r.kind == "err" and r.code == 8, f"PING during MOVE gave {r}, want E8")
    mark = dut.link.mark()
    dut.link.write(line)
    ka = await dut.link.wait_for(
        lambda m: isinstance(m, (Keepalive, Reply)) and m.id == rid, since=mark, timeout=1.0
    )
    expect(isinstance(ka, Keepalive), f"retry of the running id gave {ka}")
    done = await dut.link.final_reply(rid, since=since, timeout=dut.timeout(3.0))
    expect(done.ok and done.fields.get("x") == "90000", f"MOVE ended with {done}")
    finals = [m for m in dut.link.messages(since) if isinstance(m, Reply) and m.id == rid]
    expect(len(finals) == 1, f"{len(finals)} final replies for one MOVE")
    await dut.ok("PING")


async def check_reset_detection(dut: DeviceUnderTest) -> None:
    """A reset increments the boot counter, reports its cause and loses the homed flags."""
    rig = dut.need_rig()
    await ensure_homed(dut)
    boot = int((await dut.ok("HELLO")).fields["boot"])
    since = dut.link.mark()
    rig.reset()
    ev = await dut.link.wait_for(
        lambda m: isinstance(m, Event) and m.name == "BOOT", since=since, timeout=dut.timeout(2.0)
    )
    assert isinstance(ev, Event)
    hello = await dut.ok("HELLO")
    expect(int(hello.fields["boot"]) == boot + 1, f"boot {hello.fields['boot']} after {boot}")
    expect(hello.fields["reset"] == "EXT", f"reset cause {hello.fields['reset']}")
    expect(ev.fields.get("boot") == hello.fields["boot"], "BOOT event and HELLO disagree")
    expect(ev.seq == 1, f"event counter after reset starts at {ev.seq}")
    st = await dut.status()
    expect(st["homed"] == "-" and st["state"] == "IDLE", f"status after reset {st}")
    r = await dut.request("MOVE", "X=1000")
    expect(r.kind == "err" and r.code == 10, f"MOVE after reset gave {r}, want E10")


async def check_limit_hit(dut: DeviceUnderTest) -> None:
    """A limit switch closing during a move stops it: E17, alarm A3, axis not homed."""
    rig = dut.need_rig()
    await ensure_homed(dut)
    await dut.ok("MOVE", "X=20000", "Y=20000", sim_timeout=4.0)
    rid = dut.link.new_id()
    since = dut.link.mark()
    dut.link.write(encode_request(rid, "MOVE", "X=900000"))
    await dut.sleep(0.3)
    rig.limit("X", True)
    al = await dut.link.wait_for(lambda m: isinstance(m, Alarm), since=since, timeout=2.0)
    assert isinstance(al, Alarm)
    expect(al.code == 3 and al.fields.get("axis") == "X", f"alarm {al}")
    r = await dut.link.final_reply(rid, since=since, timeout=2.0)
    expect(r.kind == "err" and r.code == 17, f"MOVE ended with {r}, want E17")
    s1 = rig.steps()
    await dut.sleep(0.2)
    expect(rig.steps() == s1, "motors still stepping after the limit hit")
    st = await dut.status()
    expect(st["state"] == "ALARM" and st["alarm"] == "3", f"status {st}")
    expect("X" not in st["homed"], "X still homed after a hard limit")
    rig.limit("X", None)
    expect((await dut.request("CLEAR")).ok, "CLEAR after the limit opened failed")
